"""The proposed model-free PPC law (Li, Gao, Zhang, Symmetry 2026, section 4), signs as in SPEC 3.

    alpha   = 1/2 - 1/2 cos(pi t / t_u)  (t < t_u), 1 after
    lambda1 = alpha e,            e = q - q_d
    chi     = tan(pi lambda1 / (2 w1))
    theta   = -a chi
    lambda2 = alpha dq - theta
    beta    = 1 / (w2 cos^2(pi lambda2 / (2 w2)))
    delta   = tan(pi lambda2 / (2 w2))
    tau     = -c beta delta
"""
from __future__ import annotations

import math

import numpy as np

from ppc_gym.control.base import Controller, guard, positive


def alpha(t, t_u: float):
    """Error tuning function: 0 at t = 0, rising smoothly to 1 at t = t_u and 1 after."""
    t = np.asarray(t, dtype=float)
    return np.where(t < t_u, 0.5 - 0.5 * np.cos(np.pi * np.minimum(t, t_u) / t_u), 1.0)


class ProposedPPC(Controller):
    """Model-free PPC keeping |lambda1_j| < w1_j and |lambda2_j| < w2_j.

    Per joint: w1 (position-error bound, rad), w2 (bound of lambda2, rad/s), a, c (gains);
    t_u (s) is the ramp time of alpha. Outside the domain the law saturates its ratios at
    RATIO_MAX and sets `domain_violation`; it never returns NaN or inf.
    """

    name = "ppc"

    def __init__(self, w1, w2, a, c, t_u: float = 1.0, n: int | None = None):
        n = n if n is not None else int(np.size(w1))
        super().__init__(n)
        self.w1 = positive(w1, n, "w1")
        self.set_gains(a=a, c=c, w2=w2)
        if not (math.isfinite(t_u) and t_u > 0):
            raise ValueError(f"t_u must be > 0, got {t_u}")
        self._t_u = float(t_u)
        self.lambda1 = np.zeros(n)
        self.lambda2 = np.zeros(n)
        self._flags2 = np.zeros(n, dtype=bool)

    @property
    def t_u(self) -> float:
        return self._t_u

    def set_gains(self, a=None, c=None, w2=None) -> None:
        """Change gains in place (the env's action does this between decisions)."""
        if a is not None:
            self.a = positive(a, self.n, "a")
        if c is not None:
            self.c = positive(c, self.n, "c")
        if w2 is not None:
            self.w2 = positive(w2, self.n, "w2")

    def reset(self) -> None:
        super().reset()
        self.lambda1[:] = 0.0
        self.lambda2[:] = 0.0

    def alpha(self, t: float) -> float:
        return 0.5 - 0.5 * math.cos(math.pi * t / self._t_u) if t < self._t_u else 1.0

    def transformed_errors(self, t: float, q, dq, q_d) -> tuple[np.ndarray, np.ndarray]:
        """(lambda1, lambda2) for a state, without the domain guard."""
        al = self.alpha(t)
        lambda1 = al * (np.asarray(q) - q_d)
        chi = np.tan((0.5 * np.pi) * lambda1 / self.w1)
        return lambda1, al * np.asarray(dq) + self.a * chi

    def __call__(self, t, q, dq, q_d, dq_d=None) -> np.ndarray:
        al = self.alpha(t)
        self.lambda1 = al * (q - q_d)
        r1 = guard(self.lambda1 / self.w1, self.domain_violation)
        chi = np.tan((0.5 * np.pi) * r1)
        self.lambda2 = al * dq + self.a * chi
        r2 = guard(self.lambda2 / self.w2, self._flags2)
        self.domain_violation |= self._flags2
        half_angle = (0.5 * np.pi) * r2
        cos = np.cos(half_angle)
        beta = 1.0 / (self.w2 * cos * cos)
        delta = np.tan(half_angle)
        return -self.c * beta * delta

    def params(self) -> dict:
        return {"controller": self.name, "t_u": self._t_u, "w1": self.w1.tolist(), "w2": self.w2.tolist(),
                "a": self.a.tolist(), "c": self.c.tolist()}
