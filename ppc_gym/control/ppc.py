"""The proposed model-free PPC law (Li, Gao, Zhang, Symmetry 2026, section 4) as a controller.

The law itself, with its signs, is `ppc_gym.control.law` (docs/method.md, "The proposed law"); this module
holds its state between steps and its gains.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from ppc_gym.control import law
from ppc_gym.control.base import Controller, positive
from ppc_gym.control.law import DEFAULT_T_U
from ppc_gym.settings import GainFile, Positive, PositivePerJoint

# The public names of the law over arrays (the notebooks and tests import them from here).
alpha = law.alpha_curve
ppc_law = law.law_over_joints


def _floats(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


class ProposedPPC(Controller):
    """Model-free PPC keeping |lambda1_j| < w1_j and |lambda2_j| < w2_j.

    Per joint: w1 (position-error bound, rad), w2 (bound of lambda2, rad/s), a, c (gains);
    t_u (s) is the ramp time of alpha. Outside the domain the law saturates its ratios at
    RATIO_MAX and sets `domain_violation`; it never returns NaN or inf.
    """

    name = "ppc"

    class Gains(GainFile):
        """A PPC gain set: w2, a, c per joint (a list, or one number for every joint) and t_u."""

        controller: Literal["ppc"]
        w2: PositivePerJoint
        a: PositivePerJoint
        c: PositivePerJoint
        t_u: Positive = DEFAULT_T_U

    @classmethod
    def from_gains(cls, gains: dict, n: int, w1, dt: float, effort_limit=None) -> "ProposedPPC":
        """The law for n joints from a gain set's values; w1 is the task's."""
        return cls(w1=w1, n=n, **gains)

    def __init__(self, w1, w2, a, c, t_u: float = DEFAULT_T_U, n: int | None = None):
        n = n if n is not None else int(np.size(w1))
        super().__init__(n)
        self.w1 = positive(w1, n, "w1")
        self.set_gains(a=a, c=c, w2=w2)
        if not (math.isfinite(t_u) and t_u > 0):
            raise ValueError(f"t_u must be > 0, got {t_u}")
        self._t_u = float(t_u)
        self._reset_state()

    # __call__ runs law.joint_law per joint in floats and keeps lambda1, lambda2 and the domain flags
    # as Python lists (a loop over 7 floats is faster than numpy calls on 7-vectors); the attributes
    # hand them out as arrays.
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
        return law.alpha(t, self._t_u)

    def transformed_errors(self, t: float, q, dq, q_d) -> tuple[np.ndarray, np.ndarray]:
        """(lambda1, lambda2) for a state (chi guarded as in the law, so both stay finite)."""
        al = self.alpha(t)
        lambda1 = al * (np.asarray(q, float) - q_d)
        return lambda1, law.lambda2(al * np.asarray(dq, float), self.a, law.chis(lambda1, self.w1))

    def __call__(self, t, q, dq, q_d, dq_d=None) -> np.ndarray:
        al = self.alpha(t)
        joint_law = law.joint_law
        tau, lambda1, lambda2, violation = [], [], [], []
        for qj, q_dj, dqj, w1j, w2j, aj, cj in zip(
            _floats(q), _floats(q_d), _floats(dq), self.w1.tolist(), self.w2.tolist(), self.a.tolist(), self.c.tolist()
        ):
            tj, l1, l2, outside = joint_law(al, qj - q_dj, dqj, w1j, w2j, aj, cj)
            tau.append(tj)
            lambda1.append(l1)
            lambda2.append(l2)
            violation.append(outside)
        self._lambda1, self._lambda2, self._violation = lambda1, lambda2, violation
        self.violated = True in violation
        return np.array(tau)

    def params(self) -> dict:
        return {
            "controller": self.name,
            "t_u": self._t_u,
            "w1": self.w1.tolist(),
            "w2": self.w2.tolist(),
            "a": self.a.tolist(),
            "c": self.c.tolist(),
        }
