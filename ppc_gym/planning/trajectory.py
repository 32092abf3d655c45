"""Joint references q_d(t), dq_d(t) sampled at the control rate."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reference:
    """A joint trajectory on a uniform grid t = k dt, k = 0..N-1 (arrays of shape (N, n))."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray

    def __post_init__(self):
        if self.q.shape != self.dq.shape or self.q.shape[0] != self.t.shape[0]:
            raise ValueError(f"reference arrays disagree: t {self.t.shape}, q {self.q.shape}, dq {self.dq.shape}")
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.dq))):
            raise ValueError("reference must be finite")

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def steps(self) -> int:
        return int(self.t.shape[0])


def time_grid(duration: float, dt: float) -> np.ndarray:
    if duration <= 0 or dt <= 0:
        raise ValueError(f"duration and dt must be > 0, got {duration}, {dt}")
    return np.arange(int(round(duration / dt)) + 1) * dt


def sinusoid(amplitude, period_s, offset, duration: float, dt: float) -> Reference:
    """q_d = A sin(2 pi t / T) + offset per joint, as in the paper's Case 1."""
    A, T, off = (np.asarray(v, dtype=float) for v in (amplitude, period_s, offset))
    t = time_grid(duration, dt)
    w = 2.0 * np.pi / T
    phase = np.outer(t, w)
    return Reference(t=t, q=A * np.sin(phase) + off, dq=A * w * np.cos(phase))


def from_arrays(t, q_d, dt: float) -> Reference:
    """A reference from user samples (t, q_d), resampled on the control grid by a C1 cubic."""
    from scipy.interpolate import CubicSpline

    t = np.asarray(t, dtype=float)
    q_d = np.asarray(q_d, dtype=float)
    if t.ndim != 1 or q_d.ndim != 2 or q_d.shape[0] != t.shape[0] or t.shape[0] < 2:
        raise ValueError(f"reference needs t of shape (N,) and q_d of shape (N, n), got {t.shape}, {q_d.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("reference times must increase strictly")
    spline = CubicSpline(t - t[0], q_d, bc_type="clamped")
    grid = time_grid(t[-1] - t[0], dt)
    return Reference(t=grid, q=spline(grid), dq=spline(grid, 1))
