"""Joint-space PID in torque (docs/method.md, "The baselines"): tau = P e_c + I int(e_c) dt + D de_c, e_c = q_d - q."""

from __future__ import annotations

from typing import Literal

import numpy as np

from ppc_gym.control.base import Controller, per_joint
from ppc_gym.settings import GainFile, NonNegativePerJoint


class PID(Controller):
    """PID per joint. `dt` is the integration step; with `anti_windup` the integral term is
    clamped to +-tau_limit (off by default: the paper's PID has none)."""

    name = "pid"

    class Gains(GainFile):
        """A PID gain set: P, I, D per joint (a list, or one number for every joint), anti_windup."""

        controller: Literal["pid"]
        P: NonNegativePerJoint  # a negative gain pushes away from the reference (refused, as PPC's are)
        I: NonNegativePerJoint
        D: NonNegativePerJoint
        anti_windup: bool = False

    @classmethod
    def from_gains(cls, gains: dict, n: int, w1, dt: float, effort_limit=None) -> "PID":
        """PID for n joints at step dt; anti-windup clamps at the plant's effort limit."""
        return cls(dt=dt, tau_limit=effort_limit, n=n, **gains)

    def __init__(self, P, I, D, dt: float = 1e-3, anti_windup: bool = False, tau_limit=None, n: int | None = None):
        n = n if n is not None else int(np.size(P))
        super().__init__(n)
        self.P, self.I, self.D = (per_joint(v, n, k) for v, k in ((P, "P"), (I, "I"), (D, "D")))
        for k, gain in (("P", self.P), ("I", self.I), ("D", self.D)):
            if np.any(gain < 0):
                raise ValueError(f"{k} must be >= 0 for every joint, got {gain.tolist()}")
        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt = float(dt)
        self.anti_windup = bool(anti_windup)
        if self.anti_windup and tau_limit is None:
            raise ValueError("anti_windup needs tau_limit (the effort limit of each joint)")
        self.tau_limit = None if tau_limit is None else per_joint(tau_limit, n, "tau_limit")
        self.integral = np.zeros(n)

    def reset(self) -> None:
        super().reset()
        self.integral[:] = 0.0

    def __call__(self, t, q, dq, q_d, dq_d) -> np.ndarray:
        e_c = q_d - q
        self.integral += e_c * self.dt
        if self.anti_windup:
            limit = self.tau_limit / np.maximum(np.abs(self.I), 1e-12)
            np.clip(self.integral, -limit, limit, out=self.integral)
        return self.P * e_c + self.I * self.integral + self.D * (dq_d - dq)

    def params(self) -> dict:
        return {
            "controller": self.name,
            "P": self.P.tolist(),
            "I": self.I.tolist(),
            "D": self.D.tolist(),
            "dt": self.dt,
            "anti_windup": self.anti_windup,
            "tau_limit": None if self.tau_limit is None else self.tau_limit.tolist(),
        }
