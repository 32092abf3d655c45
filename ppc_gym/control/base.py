"""The interface every controller implements."""

from __future__ import annotations

import numpy as np

from ppc_gym.control.law import RATIO_MAX  # the largest |ratio| the laws evaluate (PPC's and the funnel's)


def per_joint(value, n: int, name: str) -> np.ndarray:
    """A scalar or length-n sequence as a float array of n entries."""
    arr = (
        np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
        if np.ndim(value) == 0
        else np.asarray(value, dtype=float)
    )
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have {n} entries, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def positive(value, n: int, name: str) -> np.ndarray:
    arr = per_joint(value, n, name)
    if np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0 for every joint, got {arr}")
    return arr


def guard(ratio: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """Clip a transformed error ratio into the open domain (-1, 1) and flag where it was outside."""
    np.greater_equal(np.abs(ratio), RATIO_MAX, out=flags)
    if flags.any():
        ratio = np.clip(ratio, -RATIO_MAX, RATIO_MAX)
    return ratio


class Controller:
    """Base class: `reset()` before a run, then `tau = ctrl(t, q, dq, q_d, dq_d)` each step."""

    name = "controller"

    def __init__(self, n: int):
        self.n = int(n)
        self.domain_violation = np.zeros(self.n, dtype=bool)
        self.halted = False

    def reset(self) -> None:
        self.domain_violation[:] = False
        self.halted = False

    def __call__(self, t: float, q, dq, q_d, dq_d) -> np.ndarray:
        raise NotImplementedError

    def params(self) -> dict:
        """Every parameter, JSON-ready, for results.json."""
        raise NotImplementedError

    # A subclass declares `Gains`, its gain-set file's model (a ppc_gym.settings.GainFile), and builds
    # from a set's values here; laws that need the task's w1, the control period dt or the plant's
    # effort limit override this.
    @classmethod
    def from_gains(cls, gains: dict, n: int, w1, dt: float, effort_limit=None) -> "Controller":
        """The controller for n joints from a gain set's checked values (lists already n long)."""
        return cls(n=n, **gains)

    @property
    def t_u(self) -> float | None:
        return None
