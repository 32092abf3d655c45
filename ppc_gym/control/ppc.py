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

from ppc_gym.control.base import RATIO_MAX, Controller, positive


def alpha(t, t_u: float):
    """Error tuning function: 0 at t = 0, rising smoothly to 1 at t = t_u and 1 after."""
    t = np.asarray(t, dtype=float)
    return np.where(t < t_u, 0.5 - 0.5 * np.cos(np.pi * np.minimum(t, t_u) / t_u), 1.0)


HALF_PI = 0.5 * math.pi


def ppc_law(t: float, q, dq, q_d, w1, w2, a, c, t_u: float):
    """The law over arrays of joints: (tau, lambda1, lambda2, domain_violation).

    The plain statement of SPEC 3 with its domain guard (ratios held inside +-RATIO_MAX).
    `ProposedPPC.__call__` computes the same per joint in floats, which is 3x faster on 7 joints;
    the tests hold the two equal.
    """
    al = float(alpha(t, t_u))
    lambda1 = al * (np.asarray(q, float) - q_d)
    r1 = lambda1 / w1
    chi = np.tan(HALF_PI * np.clip(r1, -RATIO_MAX, RATIO_MAX))
    lambda2 = al * np.asarray(dq, float) + a * chi
    r2 = lambda2 / w2
    half_angle = HALF_PI * np.clip(r2, -RATIO_MAX, RATIO_MAX)
    beta = 1.0 / (w2 * np.cos(half_angle) ** 2)
    tau = -c * beta * np.tan(half_angle)
    return tau, lambda1, lambda2, (np.abs(r1) >= RATIO_MAX) | (np.abs(r2) >= RATIO_MAX)


def _floats(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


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
        self._reset_state()

    # The hot path (__call__) is `ppc_law` transcribed per joint in floats, and keeps lambda1,
    # lambda2 and the domain flags as Python lists (a loop over 7 floats costs ~13 us where the
    # ~20 numpy calls of ppc_law on 7-vectors cost ~35 us); the attributes hand them out as arrays.
    @property
    def lambda1(self) -> np.ndarray:
        return np.array(self._lambda1)

    @property
    def lambda2(self) -> np.ndarray:
        return np.array(self._lambda2)

    @property
    def domain_violation(self) -> np.ndarray:
        return np.array(self._violation, dtype=bool)

    @domain_violation.setter
    def domain_violation(self, value) -> None:
        self._violation = np.broadcast_to(np.asarray(value, dtype=bool), (self.n,)).tolist()

    def _reset_state(self) -> None:
        self._lambda1 = [0.0] * self.n
        self._lambda2 = [0.0] * self.n
        self._violation = [False] * self.n
        self.violated = False  # any joint outside the domain on the last call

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
        self._reset_state()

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
        lambda1, lambda2, violation, tau = [], [], [], []
        for qj, q_dj, dqj, w1j, w2j, aj, cj in zip(_floats(q), _floats(q_d), _floats(dq), self.w1.tolist(),
                                                     self.w2.tolist(), self.a.tolist(), self.c.tolist()):
            l1 = al * (qj - q_dj)
            r1 = l1 / w1j
            out1 = abs(r1) >= RATIO_MAX  # the guard of base.guard, inlined: this loop is the hot path
            if out1:
                r1 = RATIO_MAX if r1 > 0 else -RATIO_MAX
            chi = math.tan(HALF_PI * r1)
            l2 = al * dqj + aj * chi
            r2 = l2 / w2j
            out2 = abs(r2) >= RATIO_MAX
            if out2:
                r2 = RATIO_MAX if r2 > 0 else -RATIO_MAX
            half_angle = HALF_PI * r2
            cos = math.cos(half_angle)
            beta = 1.0 / (w2j * cos * cos)
            delta = math.tan(half_angle)
            tau.append(-cj * beta * delta)
            lambda1.append(l1)
            lambda2.append(l2)
            violation.append(out1 or out2)
        self._lambda1, self._lambda2, self._violation = lambda1, lambda2, violation
        self.violated = True in violation
        return np.array(tau)

    def params(self) -> dict:
        return {"controller": self.name, "t_u": self._t_u, "w1": self.w1.tolist(), "w2": self.w2.tolist(),
                "a": self.a.tolist(), "c": self.c.tolist()}
