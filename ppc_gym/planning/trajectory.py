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
    grid = time_grid(t[-1] - t[0], dt)
    if grid.size < 2:  # one sample is no reference: a run needs a step
        raise ValueError(
            f"reference t must last at least one control period ({dt:g} s), got t from {t[0]:g} to {t[-1]:g} s"
        )
    spline = CubicSpline(t - t[0], q_d, bc_type="clamped")
    return Reference(t=grid, q=spline(grid), dq=spline(grid, 1))


def time_parameterise(
    path, speed_limit, accel_limit, dt: float, hold_s: float = 0.0, gridpoints: int | None = None
) -> Reference:
    """A C1 reference along a joint path, time-optimal within |dq_j| <= speed_limit_j and
    |ddq_j| <= accel_limit_j (toppra), starting and ending at rest, sampled at dt.

    The geometric curve is the clamped cubic spline through the waypoints, parameterised by
    chord length; toppra's constant-acceleration parametrisation makes q_d C1 with bounded
    q_d, dq_d. `hold_s` appends a rest at the goal (the controller settles there).
    """
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    path = np.asarray(path, dtype=float)
    n = path.shape[1] if path.ndim == 2 else 0
    if path.ndim != 2 or path.shape[0] < 2:
        raise ValueError(f"path needs at least two waypoints of shape (K, n), got {path.shape}")
    vmax = _limit(speed_limit, n, "speed_limit")
    amax = _limit(accel_limit, n, "accel_limit")
    s = path_parameter(path)
    curve = ta.SplineInterpolator(s, path, bc_type="clamped")
    ta.setup_logging("WARNING")
    instance = algo.TOPPRA(
        [
            constraint.JointVelocityConstraint(np.c_[-vmax, vmax]),
            constraint.JointAccelerationConstraint(np.c_[-amax, amax]),
        ],
        curve,
        gridpoints=np.linspace(0.0, s[-1], gridpoints or _gridpoints(path)),
        parametrizer="ParametrizeConstAccel",
    )
    traj = instance.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise RuntimeError("toppra found no time parameterisation of the path (limits too tight?)")
    t = time_grid(traj.duration + max(hold_s, 0.0), dt)
    inside = np.minimum(t, traj.duration)  # past the end: rest at the goal
    q = traj(inside)
    dq = np.where((t <= traj.duration)[:, None], traj(inside, 1), 0.0)
    dq[0] = 0.0
    q[0] = path[0]
    return Reference(t=t, q=q, dq=dq)


def path_parameter(path: np.ndarray) -> np.ndarray:
    """Cumulative chord length of the waypoints (max-norm, rad), strictly increasing."""
    steps = np.abs(np.diff(path, axis=0)).max(axis=1)
    if np.any(steps <= 0):
        raise ValueError("path has repeated waypoints")
    return np.r_[0.0, np.cumsum(steps)]


def _gridpoints(path: np.ndarray) -> int:
    # toppra's grid must resolve the spline between waypoints: toppra holds the limits at its grid
    # points only, and 50 a waypoint let the shelf's path (short segments beside long ones) reach
    # 2.20 rad/s^2 under a 2.0 limit; 100 a waypoint keeps it within 4 %
    return int(np.clip(100 * path.shape[0], 200, 2000))


def _limit(value, n: int, name: str) -> np.ndarray:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"{name} must be {n} positive finite values, got {value}")
    return v
