"""Two-funnel prescribed-performance law (Karayiannidis et al.; the paper's "Yiannis's PPC").
See docs/method.md, "The baselines".

    rho_q = (rho_q0 - rho_qinf) exp(-l_q t) + rho_qinf
    xi_q  = e / rho_q,                 eps_q = ln((1 + xi_q) / (1 - xi_q))
    dq_r  = dq_d - K_q eps_q
    xi_y  = (dq - dq_r) / rho_y,       eps_y = ln((1 + xi_y) / (1 - xi_y))
    tau   = -K_y eps_y

With `scaled=True` each eps is multiplied by 2 / (1 - xi^2), the variant in which the gain grows
as the error nears its funnel. The robot's safety halt stops the run when |e_j| > halt_limit_j.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ppc_gym.control.base import Controller, guard, per_joint, positive
from ppc_gym.settings import GainFile, PerJoint, PositivePerJoint


def _log_transform(xi: np.ndarray, scaled: bool) -> np.ndarray:
    eps = np.log((1.0 + xi) / (1.0 - xi))
    return eps * (2.0 / (1.0 - xi * xi)) if scaled else eps


class TwoFunnelPPC(Controller):
    name = "funnel"

    class Gains(GainFile):
        """A two-funnel gain set, per joint (a list, or one number for every joint); rho_q "w1"
        makes the position funnel the task's safety bound."""

        controller: Literal["funnel"]
        K_q: PositivePerJoint
        K_y: PositivePerJoint
        rho_q: PositivePerJoint | Literal["w1"]
        rho_y: PositivePerJoint
        rho_q_inf: PositivePerJoint | Literal["w1"] | None = None
        l_q: PerJoint = 0.0
        halt_limit: PositivePerJoint = 0.9
        scaled: bool = False

    def __init__(
        self,
        K_q,
        K_y,
        rho_q,
        rho_y,
        rho_q_inf=None,
        l_q=0.0,
        scaled: bool = False,
        halt_limit=0.9,
        n: int | None = None,
    ):
        n = n if n is not None else int(np.size(K_q))
        super().__init__(n)
        self.K_q, self.K_y = positive(K_q, n, "K_q"), positive(K_y, n, "K_y")
        self.rho_q0, self.rho_y = positive(rho_q, n, "rho_q"), positive(rho_y, n, "rho_y")
        self.rho_q_inf = self.rho_q0.copy() if rho_q_inf is None else positive(rho_q_inf, n, "rho_q_inf")
        self.l_q = per_joint(l_q, n, "l_q")
        self.scaled = bool(scaled)
        self.halt_limit = positive(halt_limit, n, "halt_limit")
        self._flags_y = np.zeros(n, dtype=bool)

    def rho_q(self, t: float) -> np.ndarray:
        return (self.rho_q0 - self.rho_q_inf) * np.exp(-self.l_q * t) + self.rho_q_inf

    def __call__(self, t, q, dq, q_d, dq_d) -> np.ndarray:
        e = q - q_d
        if np.any(np.abs(e) > self.halt_limit):
            self.halted = True
        xi_q = guard(e / self.rho_q(t), self.domain_violation)
        dq_r = dq_d - self.K_q * _log_transform(xi_q, self.scaled)
        xi_y = guard((dq - dq_r) / self.rho_y, self._flags_y)
        self.domain_violation |= self._flags_y
        return -self.K_y * _log_transform(xi_y, self.scaled)

    def params(self) -> dict:
        return {
            "controller": self.name,
            "K_q": self.K_q.tolist(),
            "K_y": self.K_y.tolist(),
            "rho_q": self.rho_q0.tolist(),
            "rho_q_inf": self.rho_q_inf.tolist(),
            "l_q": self.l_q.tolist(),
            "rho_y": self.rho_y.tolist(),
            "scaled": self.scaled,
            "halt_limit": self.halt_limit.tolist(),
        }
