"""Controllers: pure numpy, vectorised over joints, no MuJoCo.

Every controller maps (t, q, dq, q_d, dq_d) to a joint torque and keeps the flags of its last
call: `domain_violation` (per joint, the law had to saturate its transformation) and `halted`
(a safety halt, for laws that have one).
"""
from ppc_gym.control.base import Controller
from ppc_gym.control.funnel import TwoFunnelPPC
from ppc_gym.control.pid import PID
from ppc_gym.control.ppc import ProposedPPC, alpha, ppc_law

__all__ = ["Controller", "ProposedPPC", "PID", "TwoFunnelPPC", "alpha", "make_controller", "ppc_law"]


def make_controller(kind: str, **params) -> Controller:
    """Controller by name: `ppc`, `pid` or `funnel`, with its parameters as keywords."""
    classes = {"ppc": ProposedPPC, "pid": PID, "funnel": TwoFunnelPPC}
    if kind not in classes:
        raise ValueError(f"unknown controller {kind!r}; expected one of {sorted(classes)}")
    return classes[kind](**params)
