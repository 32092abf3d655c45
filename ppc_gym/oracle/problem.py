"""The collocation problem of a start-up (`StartupProblem`: the normalised errors at every physics step, the
torques by MuJoCo's discrete inverse dynamics) and the bracketed limit it gives (`Limit`)."""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, field
import mujoco
import numpy as np
from ppc_gym import interrupts
from ppc_gym.plant.sim import Plant


@dataclass
class Limit:
    """The bracketed limit of one start-up: lower <= true limit <= upper (upper: replayed).

    Attributes
    ----------
    lower : float
        The worst |e|/w1 no torque sequence within the effort limits can beat (see `lower_method`).
    upper : float
        The worst |e|/w1 of the optimal torques replayed through the Plant.
    converged : bool
        The SLP certified a local optimum.
    t_u, t_end : float
        The judged window, s.
    payload_kg : float
        The payload, kg.
    upper_per_joint : list of float
        The replayed worst |e_j|/w1_j.
    tau_cmd : ndarray
        (steps, n) the commands to replay from rest at q_d(0).
    starts : list of dict
        Each start's value and convergence (multi-start evidence).
    """

    lower: float  # worst |e|/w1 no torque sequence can beat (see lower_method)
    upper: float  # worst |e|/w1 of the optimal torques replayed through the Plant
    solver_value: float  # chi at the optimiser's solution (before the replay)
    converged: bool  # the SLP certified a local optimum (no first-order descent within its radius)
    status: str  # the kept start, IPOPT's and the SLP's return status
    iterations: int
    wall_s: float
    t_u: float
    t_end: float
    payload_kg: float
    joints: list
    upper_per_joint: list  # replayed worst |e_j|/w1_j
    predicted_decrease: float  # what the last linearisation still offered within its trust region
    tau_cmd: np.ndarray = field(repr=False)  # (steps, n) commands to replay from rest at q_d(0)
    noise_ignored: bool = False  # encoder noise was in the options: the limit is the noise-free one
    lower_method: str = ""  # how the lower bound was had (exact LP, or none: 0)
    starts: list = field(default_factory=list)  # each start's value and convergence (multi-start evidence)

    @property
    def gap(self) -> float:
        return self.upper - self.lower

    def summary(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "tau_cmd"}
        out["gap"] = self.gap
        return out


class StartupProblem:
    """Torques of a start-up as a function of the normalised errors x (steps 1..N, row-major)."""

    def __init__(self, plant: Plant, t: np.ndarray, q_d: np.ndarray, w1: np.ndarray, t_u: float, t_end: float):
        self.plant, self.n, self.dt = plant, plant.n, plant.dt
        steps = int(round(t_end / self.dt))
        if q_d.shape[0] < steps + 1:
            raise ValueError(f"t_end must lie within the reference ({(q_d.shape[0] - 1) * self.dt:g} s), got {t_end}")
        self.N = steps
        self.t, self.q_d = np.asarray(t[: steps + 1], float), np.asarray(q_d[: steps + 1], float)
        self.w1 = np.asarray(w1, float)
        self.judged = np.flatnonzero((self.t >= t_u) & (np.arange(steps + 1) >= 1))  # x_0 = 0 is fixed
        self.delay = plant.options.command_delay
        self.tau_max = plant.effort_limit.copy()
        # The inverse dynamics run on a copy of the plant's model (payload and gravity compensation
        # as set by the plant), with the discrete-inverse flag so that they invert mj_step exactly.
        self.model = copy.deepcopy(plant.model)
        self.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE
        self.data = mujoco.MjData(self.model)
        self.qpos_adr, self.dof_adr = plant.qpos_adr, plant.dof_adr
        self._jac_rows, self._jac_cols = self._jacobian_pattern()

    @property
    def nx(self) -> int:
        return self.N * self.n

    def judged_x(self) -> np.ndarray:
        """Indices into x of the judged steps' errors (row-major: step, joint)."""
        return ((self.judged[:, None] - 1) * self.n + np.arange(self.n)[None, :]).ravel()

    def torque_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of tau/tau_max for every step and joint; with a command delay the first applied
        torque is the plant's zero "previous command"."""
        lo, hi = -np.ones(self.nx), np.ones(self.nx)
        lo[: self.delay * self.n] = hi[: self.delay * self.n] = 0.0  # what the delay applies before any command
        return lo, hi

    def positions(self, x: np.ndarray) -> np.ndarray:
        """q_{-1}..q_N (q_{-1} = q_0: the arm starts at rest)."""
        q = self.q_d[1:] + self.w1 * np.reshape(x, (self.N, self.n))
        return np.vstack([self.q_d[:1], self.q_d[:1], q])

    def _state(self, q: np.ndarray, k: int):
        """Set (q_k, v_k, a_k) of step k from the positions q (index k + 1 is q_k)."""
        d, dt = self.data, self.dt
        d.qpos[self.qpos_adr] = q[k + 1]
        d.qvel[self.dof_adr] = (q[k + 1] - q[k]) / dt
        d.qacc[self.dof_adr] = (q[k + 2] - 2.0 * q[k + 1] + q[k]) / dt**2

    def torques(self, x: np.ndarray) -> np.ndarray:
        """(N, n) torques applied at steps 0..N-1 to move along x."""
        q, out = self.positions(x), np.empty((self.N, self.n))
        for k in range(self.N):
            self._state(q, k)
            mujoco.mj_inverse(self.model, self.data)
            out[k] = self.data.qfrc_inverse[self.dof_adr]
        return out

    def _jacobian_pattern(self):
        """Rows/columns of d(tau_k/tau_max)/dx: step k depends on x_{k-1}, x_k, x_{k+1} (x_0 fixed)."""
        rows, cols, n = [], [], self.n
        for k in range(self.N):
            for m in (k - 1, k, k + 1):
                if 1 <= m <= self.N:
                    r, c = np.meshgrid(np.arange(n) + k * n, np.arange(n) + (m - 1) * n, indexing="ij")
                    rows.append(r.ravel())
                    cols.append(c.ravel())
        return np.concatenate(rows), np.concatenate(cols)

    def jacobian_values(self, x: np.ndarray) -> np.ndarray:
        """Values of d(tau/tau_max)/dx in the order of _jacobian_pattern (mjd_inverseFD, transposed)."""
        q, dt, vals = self.positions(x), self.dt, []
        nv = self.model.nv
        dq, dv, da = (np.zeros((nv, nv)) for _ in range(3))
        sel = np.ix_(self.dof_adr, self.dof_adr)
        scale_in, scale_out = self.w1[None, :], 1.0 / self.tau_max[:, None]
        for k in range(self.N):
            self._state(q, k)
            mujoco.mjd_inverseFD(self.model, self.data, 1e-6, 0, dq, dv, da, None, None, None, None)
            Fq, Fv, Fa = dq.T[sel], dv.T[sel], da.T[sel]  # mujoco writes d f / d x transposed
            blocks = {k - 1: -Fv / dt + Fa / dt**2, k: Fq + Fv / dt - 2.0 * Fa / dt**2, k + 1: Fa / dt**2}
            for m in (k - 1, k, k + 1):
                if 1 <= m <= self.N:
                    vals.append((scale_out * blocks[m] * scale_in).ravel())
        return np.concatenate(vals)

    def commands(self, tau: np.ndarray) -> np.ndarray:
        """The commands that make the plant apply `tau` (`command_delay` steps earlier)."""
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        return np.vstack([tau[self.delay :], np.zeros((self.delay, self.n))]) if self.delay else tau


def _casadi():
    try:
        import casadi
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError("the physical-limit oracle needs casadi (IPOPT): pip install 'ppc_gym[oracle]'") from None
    return casadi


def _torque_function(problem: StartupProblem):
    """tau/tau_max as a casadi function of x, with its sparse Jacobian (mjd_inverseFD). A Ctrl-C that
    lands inside one of these Python callbacks is caught by casadi, which only warns, and IPOPT goes on:
    the returned function's `interrupted` records it, and every later call fails at once, so that IPOPT
    stops and solve_upper raises the KeyboardInterrupt itself."""
    ca = _casadi()
    interrupted = []

    def evaluate(compute):
        if interrupted or interrupts.pending():  # a signal recorded anywhere (ppc_gym.interrupts) stops IPOPT too
            interrupted.append(True)
            raise KeyboardInterrupt("stopped by the user")
        try:
            return compute()
        except KeyboardInterrupt:
            interrupted.append(True)
            raise

    nx, ng = problem.nx, problem.nx
    pattern = ca.Sparsity.triplet(ng, nx, problem._jac_rows.tolist(), problem._jac_cols.tolist())
    # casadi stores values column by column: the order that maps ours onto its pattern
    order = np.lexsort((problem._jac_rows, problem._jac_cols))

    class Jacobian(ca.Callback):
        def __init__(self, name, opts):
            ca.Callback.__init__(self)
            self.construct(name, opts)

        def get_n_in(self):
            return 2

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nx if i == 0 else ng, 1)

        def get_sparsity_out(self, i):
            return pattern

        def eval(self, arg):
            values = evaluate(lambda: problem.jacobian_values(np.asarray(arg[0]).ravel()))
            return [ca.DM(pattern, values[order])]

    class Torque(ca.Callback):
        def __init__(self):
            ca.Callback.__init__(self)
            self.construct("torque", {"enable_fd": False})

        def get_n_in(self):
            return 1

        def get_n_out(self):
            return 1

        def get_sparsity_in(self, i):
            return ca.Sparsity.dense(nx, 1)

        def get_sparsity_out(self, i):
            return ca.Sparsity.dense(ng, 1)

        def eval(self, arg):
            tau = evaluate(lambda: problem.torques(np.asarray(arg[0]).ravel()))
            return [ca.DM((tau / problem.tau_max).ravel())]

        def has_jac_sparsity(self, oind, iind):
            return True

        def get_jac_sparsity(self, oind, iind, symmetric):
            return pattern

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jacobian = Jacobian(name, opts)  # casadi does not own Python callbacks: keep it alive
            return self._jacobian

    torque = Torque()
    torque.interrupted = interrupted
    return torque
