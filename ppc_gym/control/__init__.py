"""Controllers: pure numpy, vectorised over joints, no MuJoCo.

Every controller maps (t, q, dq, q_d, dq_d) to a joint torque and keeps the flags of its last
call: `domain_violation` (per joint, the law had to saturate its transformation) and `halted`
(a safety halt, for laws that have one).
"""

from ppc_gym.control.base import Controller
from ppc_gym.control.funnel import TwoFunnelPPC
from ppc_gym.control.pid import PID
from ppc_gym.control.ppc import ProposedPPC, alpha, ppc_law

# Every controller by the name its gain files give in `controller:`; each class declares its gain
# schema (`Gains`) and how a gain set builds it (`from_gains`).
CONTROLLERS = {cls.name: cls for cls in (ProposedPPC, PID, TwoFunnelPPC)}

__all__ = ["CONTROLLERS", "Controller", "ProposedPPC", "PID", "TwoFunnelPPC", "alpha", "controller_class", "ppc_law"]


def controller_class(kind: str) -> type[Controller]:
    """The controller class of a name: `ppc`, `pid` or `funnel`."""
    if kind not in CONTROLLERS:
        raise ValueError(f"unknown controller {kind!r}; expected one of {sorted(CONTROLLERS)}")
    return CONTROLLERS[kind]
