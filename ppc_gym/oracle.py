"""The physical limit of a start-up: the smallest worst |e|/w1 that *any* torque sequence within the
effort limits can reach, bracketed from above and below.

The arm starts at rest at q_d(0) while the reference is already at full speed, so every controller
lags at first. Over a start-up window (default: judged from t_u = 0.1 s to 0.4 s) this module finds

* an upper bound: a minimax trajectory optimisation, IPOPT (through casadi, limited-memory Hessian)
  then a trust-region SLP (HiGHS) that polishes its point and decides convergence (no decrease left
  within the trust region); the optimal torques are replayed through the project's `Plant` and the
  replayed worst |e|/w1 is the reported upper bound (a torque sequence that achieves it was run);
* a lower bound where one can be had cheaply and validly: where the discrete dynamics are affine
  (one joint of constant inertia, say) the problem is a linear program and its global optimum is
  exact; on an arm with gravity, Coriolis terms and a shape-dependent inertia no cheap relaxation is
  valid and nonzero (docs/oracle.md says why), and the bound is 0. What the upper bound then has
  instead is evidence: the SLP's certificate of a local optimum and, with `multistart`, the cold and
  the warm starts' values side by side.

Several payloads are solved from the heaviest down, each warm from the previous payload's optimum
(continuation in the payload): that converges where IPOPT's cold start does not (Case 1 at 1.2 kg) and
takes a fraction of its iterations.

The optimisation is direct collocation with the exact discrete dynamics: the variables are the
normalised errors x_k = (q_k - q_d,k)/w1 at every physics step; velocities and accelerations follow
from the integrator's kinematics (v_k = (q_k - q_{k-1})/dt, a_k = (v_{k+1} - v_k)/dt, which MuJoCo's
semi-implicit Euler and implicitfast steps obey exactly) and the torque of step k is
mj_inverse(q_k, v_k, a_k) with the discrete-inverse flag, which reproduces mj_step to rounding. The
problem is: minimise the worst ratio chi subject to -chi <= x_kj <= chi on the judged steps and
|tau_kj| <= effort limit. With a command delay the plant applies the previous command, so the first
applied torque is zero and command k is the torque applied at step k + 1.

Results are cached on disk per task, payload and settings (like the planning cache).
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from ppc_gym import interrupts
from ppc_gym.design import T_END, T_U, VARIANTS  # the judged window [t_u, t_end] (s), the plant variants
from ppc_gym.plant.sim import Plant, PlantOptions

log = logging.getLogger(__name__)
ORACLE_FORMAT = 3  # bump when the computation changes, so that cached limits are recomputed
IPOPT_TOL = 1e-9  # IPOPT's scaled NLP error (reached on light payloads; heavy ones stop at MAX_ITER)
MAX_ITER = 600  # IPOPT gets within ~1e-8 of the optimum by then on Case 1; the SLP polish finishes
WARM_MAX_ITER = 200  # IPOPT from a neighbouring payload's optimum (Case 1: within 1e-6 of it by then)
SLP_MAX_ITER = 40
SLP_TOL = 1e-7  # merit decrease a converged linearisation may still predict within its trust region
SLP_RADIUS = 0.01  # trust region of the polish, in units of w1 (x is |e|/w1 per joint and step)
VIOLATION_TOL = 1e-9  # torque-box violation (relative to the effort limit) a converged point may have
# HiGHS's presolve ran for minutes on some of the SLP's LPs (Case 1 with the command delay at 2.2 kg;
# without it the same LP takes 0.05 s); the time limit only guards against another such case (an LP that
# hits it fails the SLP, and the fallbacks restart from the best point)
LP_OPTIONS = {"presolve": False, "time_limit": 60.0}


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


# ----- the collocation problem ---------------------------------------------------------------------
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


def solve_upper(
    problem: StartupProblem,
    tol: float = IPOPT_TOL,
    max_iter: int = MAX_ITER,
    x0: np.ndarray | None = None,
    mu_init: float = 0.1,
) -> dict:
    """min chi s.t. |x_kj| <= chi on the judged steps and |tau_kj| <= tau_max,j (IPOPT)."""
    ca = _casadi()
    torque = _torque_function(problem)
    z = ca.MX.sym("z", problem.nx + 1)
    x, chi = z[: problem.nx], z[problem.nx]
    idx = problem.judged_x()
    xj = x[idx.tolist()]
    g = ca.vertcat(torque(x), xj + chi, chi - xj)
    lo, hi = problem.torque_box()
    lbg = np.concatenate([lo, np.zeros(2 * idx.size)])
    ubg = np.concatenate([hi, np.full(2 * idx.size, np.inf)])
    # start: the arm held still at q_d(0) (feasible unless the payload outweighs the actuators)
    x0 = _hold_still(problem) if x0 is None else x0
    z0 = np.append(x0, np.abs(x0.reshape(problem.N, problem.n)[problem.judged - 1]).max())
    opts = {
        "ipopt": {
            "hessian_approximation": "limited-memory",
            "tol": tol,
            "constr_viol_tol": 1e-8,
            "max_iter": int(max_iter),
            "print_level": 0,
            "bound_relax_factor": 0.0,
            "mu_strategy": "adaptive",
            "mu_init": mu_init,
        },
        "print_time": False,
    }
    solver = ca.nlpsol("limit", "ipopt", {"x": z, "f": chi, "g": g}, opts)
    start = time.perf_counter()
    sol = solver(x0=z0, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    if stats["return_status"] == "User_Requested_Stop" or torque.interrupted:  # IPOPT's Ctrl-C, or a callback's
        raise KeyboardInterrupt("IPOPT stopped by the user")
    interrupts.check()  # one that casadi swallowed elsewhere
    zs = np.asarray(sol["x"]).ravel()
    return {
        "x": zs[: problem.nx],
        "chi": float(zs[-1]),
        "status": stats["return_status"],
        "converged": bool(stats["success"]) and stats["return_status"] == "Solve_Succeeded",
        "iterations": int(stats["iter_count"]),
        "wall_s": time.perf_counter() - start,
    }


def solve_slp(
    problem: StartupProblem,
    x0: np.ndarray | None = None,
    tol: float = 1e-9,
    max_iter: int = 60,
    radius: float = 1.0,
    penalty: float = 10.0,
    certificate_radius: float | None = None,
) -> dict:
    """min chi by sequential linear programming (HiGHS) with a trust region on x and an exact L1
    penalty on torque-box violation (merit chi + penalty * violation). Each LP is the problem with
    the torques linearised at x; a rejected step gets one second-order correction (the LP again with
    the torques' linearisation moved to the trial point), which keeps the torques' curvature from
    stalling the steps near a solution. It is converged at a point within the torque box when the
    LP within `certificate_radius` (default: the starting radius) predicts no decrease of the merit
    (to tol): no first-order descent is left there, so the point satisfies the KKT conditions of the
    nonlinear problem to that tolerance (a local optimum's certificate, not a global one)."""
    import scipy.sparse as sp
    from scipy.optimize import Bounds, LinearConstraint, milp

    nx = problem.nx
    certificate_radius = radius if certificate_radius is None else certificate_radius
    judged = problem.judged_x()
    lo_g, hi_g = problem.torque_box()
    x = _hold_still(problem) if x0 is None else np.asarray(x0, float).copy()

    def evaluate(x):
        g = (problem.torques(x) / problem.tau_max).ravel()
        violation = float(np.maximum(np.maximum(g - hi_g, lo_g - g), 0.0).max())
        chi = float(np.abs(x[judged]).max())
        return g, chi, violation, chi + penalty * violation

    pick = sp.csr_matrix((np.ones(judged.size), (np.arange(judged.size), judged)), shape=(judged.size, nx))
    ones = sp.csr_matrix(np.ones((judged.size, 1)))
    path = sp.vstack(
        [
            sp.hstack([pick, ones, sp.csr_matrix((judged.size, 1))]),  # x_J + d_J + chi >= 0
            sp.hstack([-pick, ones, sp.csr_matrix((judged.size, 1))]),
        ]
    )  # chi - x_J - d_J >= 0
    cost = np.zeros(nx + 2)
    cost[nx], cost[nx + 1] = 1.0, penalty  # chi, elastic slack sigma

    def step(J, x, g, radius):
        """The LP's step d and the merit it predicts: lo - sigma <= g + J d <= hi + sigma, |d| <= radius."""
        rows_up = sp.hstack([J, sp.csr_matrix((nx, 1)), sp.csr_matrix(np.ones((nx, 1)))])
        rows_down = sp.hstack([J, sp.csr_matrix((nx, 1)), -sp.csr_matrix(np.ones((nx, 1)))])
        constraints = [
            LinearConstraint(rows_up, lo_g - g, np.inf),
            LinearConstraint(rows_down, -np.inf, hi_g - g),
            LinearConstraint(path, np.concatenate([-x[judged], x[judged]]), np.inf),
        ]
        box = Bounds(
            np.concatenate([np.full(nx, -radius), [0.0, 0.0]]), np.concatenate([np.full(nx, radius), [np.inf, np.inf]])
        )
        res = milp(cost, constraints=constraints, bounds=box, options=LP_OPTIONS)
        return (None, 0.0) if res.status != 0 or res.x is None else (res.x[:nx], float(res.fun))

    g, chi, violation, merit = evaluate(x)
    start, history, converged, status, predicted = time.perf_counter(), [], False, "max_iter", math.inf
    for it in range(1, max_iter + 1):
        interrupts.check()  # a Ctrl-C or SIGTERM that HiGHS or a finalizer swallowed
        J = sp.csr_matrix((problem.jacobian_values(x), (problem._jac_rows, problem._jac_cols)), shape=(nx, nx))
        d, model = step(J, x, g, radius)
        if d is None:
            status = "LP failed"
            break
        predicted = merit - model
        boundary = np.abs(d).max() >= radius * (1 - 1e-6)
        if predicted <= tol and violation <= VIOLATION_TOL:
            certified = predicted
            if radius < certificate_radius:  # a small region predicts little near any point: certify on the full one
                d_c, model_c = step(J, x, g, certificate_radius)
                certified = merit - model_c if d_c is not None else math.inf
            if certified <= tol:
                converged, status, predicted = True, "converged", certified
                break
        g_new, chi_new, violation_new, merit_new = evaluate(x + d)
        ratio = (merit - merit_new) / predicted if predicted > 0 else 0.0
        if ratio <= 0.1:  # second-order correction: linearise about the trial point's torques
            d_soc, _ = step(J, x, g_new - J @ d, radius)
            if d_soc is not None:
                g_soc, chi_soc, violation_soc, merit_soc = evaluate(x + d_soc)
                ratio_soc = (merit - merit_soc) / predicted if predicted > 0 else 0.0
                if ratio_soc > ratio:
                    d, g_new, chi_new, violation_new, merit_new, ratio = (
                        d_soc,
                        g_soc,
                        chi_soc,
                        violation_soc,
                        merit_soc,
                        ratio_soc,
                    )
        history.append((it, chi_new, violation_new, ratio, radius))
        if ratio > 0.1:  # accept the step
            x, g, chi, violation, merit = x + d, g_new, chi_new, violation_new, merit_new
            if ratio > 0.75 and boundary:
                radius *= 2.0
        else:
            radius *= 0.25
            if radius < 1e-12:
                status = "trust region collapsed"
                break
    return {
        "x": x,
        "chi": chi,
        "violation": violation,
        "status": status,
        "converged": converged,
        "iterations": it,
        "predicted_decrease": predicted,
        "radius": radius,
        "wall_s": time.perf_counter() - start,
        "history": history,
    }


RANDOM_START_W1 = 2.0  # each of a random start's three modes per joint reaches up to this many w1


def _random_start(problem: StartupProblem, seed: int) -> np.ndarray:
    """x of the arm held still with smooth random excursions before t_u (three half-sine modes per
    joint, amplitudes uniform within RANDOM_START_W1; the whole window when t_u = 0): starts that
    swing the arm as optima do, each to be solved cold."""
    rng = np.random.default_rng(seed)
    t_swing = problem.t[problem.judged[0]] if problem.judged[0] > 1 else problem.t[-1]
    phase = np.pi * np.minimum(problem.t[1:, None], t_swing) / t_swing
    swing = sum(rng.uniform(-RANDOM_START_W1, RANDOM_START_W1, problem.n) * np.sin(m * phase) for m in (1, 2, 3))
    return _hold_still(problem) + swing.ravel()


def _hold_still(problem: StartupProblem) -> np.ndarray:
    """x of the arm held at q_d(0) throughout: a start the torques can follow unless the payload
    outweighs the actuators."""
    return ((problem.q_d[:1] - problem.q_d[1:]) / problem.w1).ravel()


# ----- replay: the proof of achievability -------------------------------------------------------------
def replay_errors(plant: Plant, tau_cmd: np.ndarray, q_d: np.ndarray, w1: np.ndarray, payload_kg: float) -> np.ndarray:
    """(steps + 1, n) signed errors e_j/w1_j at steps 0..N when the commands run from rest at q_d(0)."""
    if plant.options.q_noise_std != 0:
        raise ValueError("replay needs a noise-free plant (q_noise_std = 0)")
    plant.reset(q_d[0], payload_kg=payload_kg)
    q = [plant.data.qpos[plant.qpos_adr].copy()]
    for cmd in tau_cmd:
        plant.step(cmd)
        q.append(plant.data.qpos[plant.qpos_adr].copy())
    return (np.asarray(q) - q_d[: len(q)]) / w1


# ----- lower bound: exact where the problem is a linear program -----------------------------------------
AFFINE_SAMPLES = 32  # random states over which the dynamics are checked for being affine
AFFINE_SPEED = 10.0  # rad/s: the velocities of those states reach this far
AFFINE_TOL = 1e-9  # relative to the effort limits


def _inverse_terms(problem: StartupProblem, q: np.ndarray, v: np.ndarray):
    """(Ma, h) of f(q, v, a) = Ma a + h at one state, from n + 1 discrete inverse dynamics (exact:
    f is affine in a)."""
    m, d, n, dof = problem.model, problem.data, problem.n, problem.dof_adr
    d.qpos[problem.qpos_adr], d.qvel[dof] = q, v
    d.qacc[:] = 0.0
    mujoco.mj_inverse(m, d)
    h = d.qfrc_inverse[dof].copy()
    Ma = np.empty((n, n))
    for i in range(n):
        d.qacc[dof[i]] = 1.0
        mujoco.mj_inverse(m, d)
        Ma[:, i] = d.qfrc_inverse[dof] - h
        d.qacc[dof[i]] = 0.0
    return Ma, h


def _dynamics_affine(problem: StartupProblem, seed: int = 0) -> bool:
    """Whether the discrete inverse dynamics f = Ma(q, v) a + h(q, v) are affine in (q, v, a): for
    random pairs of states across the joint ranges (+-pi where a joint has none) and velocities up
    to AFFINE_SPEED, Ma is the same and h at the midpoint is the mean of h at the ends, to AFFINE_TOL.
    (A sampled test of the model's class, not a proof: a single hinge about the vertical with
    constant inertia passes, an arm with gravity or Coriolis terms fails.)"""
    rng = np.random.default_rng(seed)
    m, n = problem.model, problem.n
    joints = m.dof_jntid[problem.dof_adr]
    limited = m.jnt_limited[joints].astype(bool)
    lo = np.where(limited, m.jnt_range[joints, 0], -np.pi)
    hi = np.where(limited, m.jnt_range[joints, 1], np.pi)
    torque = AFFINE_TOL * problem.tau_max
    for _ in range(AFFINE_SAMPLES):
        (q1, q2), (v1, v2) = rng.uniform(lo, hi, (2, n)), rng.uniform(-AFFINE_SPEED, AFFINE_SPEED, (2, n))
        Ma1, h1 = _inverse_terms(problem, q1, v1)
        Ma2, h2 = _inverse_terms(problem, q2, v2)
        Ma_mid, h_mid = _inverse_terms(problem, 0.5 * (q1 + q2), 0.5 * (v1 + v2))
        scale = AFFINE_TOL * np.abs(Ma1).max()
        if (
            np.abs(Ma1 - Ma2).max() > scale
            or np.abs(Ma_mid - Ma1).max() > scale
            or np.any(np.abs(h_mid - 0.5 * (h1 + h2)) > torque)
        ):
            return False
    return True


def lower_bound(problem: StartupProblem, x_opt: np.ndarray) -> tuple[float, str]:
    """(value, method). Where the dynamics are affine the problem is a linear program: solved as one
    (HiGHS) its optimum is the global limit, a bound no torque sequence can beat. Elsewhere no cheap
    valid bound is known (docs/oracle.md says why): 0, which every start-up trivially respects."""
    if not _dynamics_affine(problem):
        return 0.0, "none (nonlinear dynamics): 0"
    return linearised_limit(problem, x_opt), "exact (affine dynamics: a linear program, solved globally)"


def linearised_limit(problem: StartupProblem, x_about: np.ndarray | None = None) -> float:
    """The global optimum of the problem with the torques linearised about x_about (default: the arm
    held still), a linear program (HiGHS). Exact where the dynamics are affine; elsewhere neither a
    bound nor an estimate of known sign (about holding still, Case 1 comes out 5-8 % above its
    nonlinear optimum: docs/oracle.md)."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    nx = problem.nx
    x_about = _hold_still(problem) if x_about is None else np.asarray(x_about, float)
    g = (problem.torques(x_about) / problem.tau_max).ravel()
    J = sp.csr_matrix((problem.jacobian_values(x_about), (problem._jac_rows, problem._jac_cols)), shape=(nx, nx))
    lo, hi = problem.torque_box()
    judged = problem.judged_x()
    pick = sp.csr_matrix((np.ones(judged.size), (np.arange(judged.size), judged)), shape=(judged.size, nx))
    chi = -sp.csr_matrix(np.ones((judged.size, 1)))
    # in x itself: lo <= g + J (x - x_about) <= hi and -chi <= x_J <= chi
    A = sp.vstack(
        [
            sp.hstack([J, sp.csr_matrix((nx, 1))]),
            sp.hstack([-J, sp.csr_matrix((nx, 1))]),
            sp.hstack([pick, chi]),
            sp.hstack([-pick, chi]),
        ]
    ).tocsr()
    Jx = J @ x_about
    b = np.concatenate([hi - g + Jx, g - Jx - lo, np.zeros(2 * judged.size)])
    cost = np.zeros(nx + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=A, b_ub=b, bounds=[(None, None)] * nx + [(0.0, None)], method="highs")
    if res.x is None:
        raise RuntimeError(f"linearised LP failed: {res.message}")
    return float(res.x[-1])


# ----- the limit ------------------------------------------------------------------------------------
def _optimise(
    problem: StartupProblem,
    tol: float,
    x0: np.ndarray | None = None,
    start: str = "neighbouring payload's optimum",
    cold: bool = False,
) -> dict:
    """IPOPT, cold from the arm held still (or from x0 with `cold`: a random start) or warm from x0
    (named by `start`), then the SLP polish that decides convergence; the SLP's result with the start
    and IPOPT's record."""
    if x0 is None or cold:
        ipopt = solve_upper(problem, tol=tol, x0=x0)
        if ipopt["status"] not in ("Solve_Succeeded", "Maximum_Iterations_Exceeded"):
            # IPOPT lost its way (restoration or infeasibility detected); again from where it stopped
            ipopt = solve_upper(problem, tol=tol, x0=ipopt["x"], mu_init=1e-4)
    else:  # near the optimum already: a small barrier parameter keeps IPOPT there
        ipopt = solve_upper(problem, tol=tol, x0=x0, mu_init=1e-4, max_iter=WARM_MAX_ITER)
    log.info(
        "IPOPT (%s): chi %.6f, %s after %d it, %.1f s",
        "cold" if x0 is None or cold else "warm",
        ipopt["chi"],
        ipopt["status"],
        ipopt["iterations"],
        ipopt["wall_s"],
    )
    # IPOPT's limited-memory Hessian stalls short of its tolerance on heavy payloads; a trust-region
    # SLP from its point polishes it and decides convergence (no descent left within the region).
    upper = solve_slp(problem, ipopt["x"], tol=SLP_TOL, radius=SLP_RADIUS, max_iter=SLP_MAX_ITER)
    log.info(
        "SLP: chi %.6f, %s after %d it, %.1f s", upper["chi"], upper["status"], upper["iterations"], upper["wall_s"]
    )
    upper["start"] = "held still" if x0 is None else start
    upper["summary"] = (
        f"{upper['start']}: IPOPT {ipopt['status']} after {ipopt['iterations']} it; "
        f"SLP {upper['status']} after {upper['iterations']} it"
    )
    upper["iterations"] += ipopt["iterations"]
    return upper


def limit_on_plant(
    make_plant: Callable[[], Plant],
    t: np.ndarray,
    q_d: np.ndarray,
    w1,
    payload_kg: float = 0.0,
    t_u: float = T_U,
    t_end: float = T_END,
    tol: float = IPOPT_TOL,
    x0: np.ndarray | None = None,
    multistart: bool = False,
    random_starts: int = 0,
) -> Limit:
    """The bracketed start-up limit on plants made by `make_plant` (one for the inverse dynamics, a
    fresh one for the replay), for the reference rows (t, q_d) and bounds w1. With x0 (normalised
    errors of a neighbouring payload's optimum) the solver starts there and falls back to the cold
    start only when that does not converge; multistart runs both and keeps the better. When no
    start converged, IPOPT restarts from the best point found and the SLP polishes again. Each of
    `random_starts` more starts (_random_start, seeds 0, 1, ...) is solved cold as well: the values of
    all starts are kept in `starts`, evidence of how many local optima there are and which is best.

    Parameters
    ----------
    make_plant : callable
        () -> Plant, called twice (the inverse dynamics, the replay).
    t : ndarray
        (steps,) control times of the reference, s.
    q_d : ndarray
        (steps, n) the reference's positions, rad.
    w1 : array_like
        (n,) the bounds, rad.
    payload_kg : float
        The payload the plants carry (recorded in the limit).
    t_u, t_end : float
        The judged window, s: the worst |e|/w1 over [t_u, t_end].
    tol : float
        IPOPT's tolerance.
    x0 : ndarray, optional
        A warm start (a neighbouring payload's optimum, normalised errors).
    multistart : bool
        Also solve from the cold start and keep the better optimum.
    random_starts : int
        More cold starts that swing the arm before t_u.

    Returns
    -------
    Limit
        lower <= the true limit <= upper (the optimum replayed through the Plant), with the solver's record.
    """
    _check_window(t_u, t_end)
    if isinstance(random_starts, bool) or not isinstance(random_starts, (int, np.integer)) or random_starts < 0:
        raise ValueError(f"random_starts must be a whole number >= 0, got {random_starts!r}")
    plant = make_plant()
    noisy = plant.options.q_noise_std > 0 or plant.options.dq_noise_std > 0
    plant.reset(q_d[0], payload_kg=payload_kg)
    problem = StartupProblem(plant, t, q_d, w1, t_u, t_end)
    start = time.perf_counter()

    def restart() -> None:
        # the SLP can crawl along a curved valley (Case 1 at 1.2 kg): IPOPT's quasi-Newton steps
        # from the best point so far follow it, and the SLP then certifies the end
        closest = min(runs, key=lambda r: r["chi"] + r["violation"])
        runs.append(_optimise(problem, tol, closest["x"], start="restart from the best point"))

    converged = lambda: any(r["converged"] for r in runs)  # noqa: E731
    runs = [] if x0 is None else [_optimise(problem, tol, np.asarray(x0, float))]
    if runs and not converged():
        restart()
    if multistart or not converged():
        runs.append(_optimise(problem, tol))
        if not converged():
            restart()
    for seed in range(random_starts):
        runs.append(_optimise(problem, tol, _random_start(problem, seed), start=f"random start {seed}", cold=True))
    best = min(runs, key=lambda r: (not r["converged"], r["chi"]))
    tau_cmd = problem.commands(problem.torques(best["x"]))
    fresh = make_plant()
    if noisy:  # the limit is the noise-free one: replay on the same plant without encoder noise
        fresh = Plant(fresh.model, fresh.joint_names, replace(fresh.options, q_noise_std=0.0, dq_noise_std=0.0))
    replayed = np.abs(replay_errors(fresh, tau_cmd, problem.q_d, problem.w1, payload_kg)[problem.judged]).max(axis=0)
    lower, lower_method = lower_bound(problem, best["x"])
    log.info("replayed %.6f, lower bound %.6f after %.1f s in all", replayed.max(), lower, time.perf_counter() - start)
    return Limit(
        lower=lower,
        upper=float(replayed.max()),
        solver_value=best["chi"],
        converged=best["converged"],
        status=best["summary"],
        iterations=sum(r["iterations"] for r in runs),
        wall_s=time.perf_counter() - start,
        t_u=float(t_u),
        t_end=float(t_end),
        payload_kg=float(payload_kg),
        joints=list(plant.joint_names),
        upper_per_joint=replayed.tolist(),
        predicted_decrease=float(best["predicted_decrease"]),
        tau_cmd=tau_cmd,
        noise_ignored=noisy,
        lower_method=lower_method,
        starts=[{"start": r["start"], "value": r["chi"], "converged": r["converged"]} for r in runs],
    )


def _check_window(t_u: float, t_end: float) -> None:
    from ppc_gym.checks import number

    number(t_u, "t_u (s)", low=0.0)
    number(t_end, "t_end (s)", low=0.0, low_open=True)
    if t_end <= t_u:
        raise ValueError(
            f"t_end must exceed t_u: the window [t_u, t_end] is where errors are judged; got t_u={t_u}, t_end={t_end}"
        )


def physical_limit(
    task,
    payload_kg: float | None = None,
    options: PlantOptions | None = None,
    t_u: float = T_U,
    t_end: float = T_END,
    use_cache: bool = True,
    multistart: bool = False,
    random_starts: int = 0,
) -> Limit:
    """The bracketed start-up limit of a task (a Task or its name) at a payload on a plant variant
    (command delay included; encoder noise is left out), cached on disk."""
    from ppc_gym.tasks import Task, load_task

    task = task if isinstance(task, Task) else load_task(task)
    payload = task.payload_kg if payload_kg is None else float(payload_kg)
    return physical_limits(task, [payload], options, t_u, t_end, use_cache, multistart, random_starts=random_starts)[0]


def physical_limits(
    task,
    payloads,
    options: PlantOptions | None = None,
    t_u: float = T_U,
    t_end: float = T_END,
    use_cache: bool = True,
    multistart: bool = False,
    report: Callable[[Limit], None] | None = None,
    random_starts: int = 0,
) -> list[Limit]:
    """The limits at several payloads (in their order), solved from the heaviest down, each warm
    from the previous converged optimum (or from the nearest payload the cache holds): continuation
    in the payload, which converges where cold starts do not and costs a fraction of their time.
    Needs the oracle extra (casadi). Each limit is cached on disk by task, payload, plant and window.

    Parameters
    ----------
    task : str or Task
        case1, case2, an env id or a task YAML file (`tasks.load_task`), or the Task.
    payloads : sequence of float
        Payloads, kg.
    options : PlantOptions, optional
        The plant (its command delay and model mismatches count; encoder noise is ignored, and said in
        `Limit.noise_ignored`).
    t_u, t_end : float
        The judged window, s (default: `design.T_U`, the law's t_u, to `design.T_END`).
    use_cache : bool
        Read limits already on disk (False: recompute, and write them).
    multistart : bool
        Also solve every payload from the cold start and keep the better optimum.
    report : callable, optional
        Called with each Limit as it is had.
    random_starts : int
        More cold starts per payload that swing the arm before t_u (evidence of a global optimum).

    Returns
    -------
    list of Limit
        One per payload, in the order given.
    """
    from ppc_gym.experiment import make_plant
    from ppc_gym.tasks import Task, load_task

    task = task if isinstance(task, Task) else load_task(task)
    options = replace(options or PlantOptions(), q_noise_std=0.0, dq_noise_std=0.0)
    dt = make_plant(task, options).dt
    ref, w1 = task.reference(dt), task.w1(dt)
    q_window = ref.q[: int(round(t_end / dt)) + 1]
    group = cache_key(task, None, options, t_u, t_end, q_window, w1, dt, multistart, random_starts)
    found, previous = {}, None
    for payload in sorted({float(p) for p in payloads}, reverse=True):

        def compute(payload=payload, warm=previous) -> Limit:
            if warm is None and use_cache:
                warm = _nearest_cached(task, group, payload)
            x0 = None if warm is None else _errors_of(task, options, ref, w1, warm)
            return limit_on_plant(
                lambda: make_plant(task, options),
                ref.t,
                ref.q,
                w1,
                payload,
                t_u,
                t_end,
                x0=x0,
                multistart=multistart,
                random_starts=random_starts,
            )

        if use_cache:
            key = cache_key(task, payload, options, t_u, t_end, q_window, w1, dt, multistart, random_starts)
            limit = _cached(cache_path(task, key), key, compute, group)
        else:
            limit = compute()
        found[payload] = limit
        previous = limit if limit.converged else previous
        if report is not None:
            report(limit)
    return [found[float(p)] for p in payloads]


def _errors_of(task, options: PlantOptions, ref, w1, limit: Limit) -> np.ndarray:
    """The normalised errors x of a limit's optimum (its commands replayed on the task's plant)."""
    from ppc_gym.experiment import make_plant

    e = replay_errors(make_plant(task, options), limit.tau_cmd, ref.q, w1, limit.payload_kg)
    return e[1:].ravel()


# ----- the disk cache --------------------------------------------------------------------------------
def cache_key(
    task,
    payload_kg: float | None,
    options: PlantOptions,
    t_u: float,
    t_end: float,
    q_d: np.ndarray,
    w1: np.ndarray,
    dt: float,
    multistart: bool = False,
    random_starts: int = 0,
) -> str:
    """A hash of everything the limit depends on: model file, joints, reference rows, w1, payload,
    plant options, window, solver settings and this module's format (payload None: the key of the
    group of entries that differ in payload alone, whose optima warm-start each other)."""
    from ppc_gym.planning.pipeline import scene_files

    blob = {
        "format": ORACLE_FORMAT,
        # the model and the files it includes (an edit of the arm that a shelf scene includes counts)
        "model_sha256": [hashlib.sha256(f.read_bytes()).hexdigest() for f in scene_files(task.model)],
        "joints": list(task.joints),
        "q_d_sha256": hashlib.sha256(np.ascontiguousarray(q_d).tobytes()).hexdigest(),
        "w1": np.asarray(w1, float).tolist(),
        "payload_kg": None if payload_kg is None else float(payload_kg),
        "options": _key_options(options),
        "multistart": bool(multistart),
        "t_u": float(t_u),
        "t_end": float(t_end),
        "dt": float(dt),
        "tol": [IPOPT_TOL, SLP_TOL, SLP_RADIUS],
        "iterations": [MAX_ITER, WARM_MAX_ITER, SLP_MAX_ITER],
        "affine_check": [AFFINE_SAMPLES, AFFINE_SPEED, AFFINE_TOL],
    }
    if random_starts:  # only then, so that the keys of entries made without random starts stay as they were
        blob["random_starts"] = [int(random_starts), RANDOM_START_W1]
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def _key_options(options: PlantOptions) -> dict:
    """The plant options as cache keys record them: options added later are left out at their
    defaults and a delay of 0 or 1 period reads as the flag it was, so that earlier keys stay valid."""
    later = {"damping": None, "frictionloss": None, "link_mass_scale": 1.0}
    blob = {k: v for k, v in asdict(options).items() if later.get(k, object()) != v}
    if blob["command_delay"] <= 1:
        blob["command_delay"] = bool(blob["command_delay"])
    return blob


def cache_path(task, key: str) -> Path:
    from ppc_gym.planning.pipeline import cache_dir

    return cache_dir() / "oracle" / f"{task.id}_{key}.json"


def _cached(path: Path, key: str, compute: Callable[[], Limit], group: str | None = None) -> Limit:
    """The entry at path when it is whole and made for `key`, else computed and written atomically
    (under a lock, so that parallel callers compute it once), with its group key."""
    from filelock import FileLock

    from ppc_gym.atomic import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{path}.lock"):
        found = _read_entry(path, key)
        if found is not None:
            return found
        limit = compute()
        entry = {"key": key, "group": group, "summary": limit.summary(), "tau_cmd": limit.tau_cmd.tolist()}
        write_text(path, json.dumps(entry, allow_nan=False))
        return limit


def _read_entry(path: Path, key: str) -> Limit | None:
    import warnings

    if not path.exists():
        return None
    try:
        entry = json.loads(path.read_text())
        if entry.get("key") != key:
            raise ValueError(f"made for inputs {entry.get('key')}, these are {key}")
        summary = dict(entry["summary"])
        summary.pop("gap")
        return Limit(**summary, tau_cmd=np.asarray(entry["tau_cmd"], float))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        warnings.warn(f"oracle cache entry {path} is unusable ({exc}); recomputing it", stacklevel=3)
        return None


def _nearest_cached(task, group: str, payload_kg: float) -> Limit | None:
    """The converged cache entry of the same group (task, plant options, window) nearest in payload."""
    best, distance = None, math.inf
    for path in cache_path(task, "*").parent.glob(f"{task.id}_*.json"):
        try:
            entry = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        summary = entry.get("summary", {})
        gap = abs(summary.get("payload_kg", math.inf) - payload_kg)
        if entry.get("group") == group and summary.get("converged") and 0 < gap < distance:
            found = _read_entry(path, entry.get("key"))
            best, distance = (found, gap) if found is not None else (best, distance)
    return best


# ----- rows for the tuner comparison -------------------------------------------------------------------
def limit_rows(task_name: str, payloads, variants, t_u: float = T_U, t_end: float = T_END) -> list[dict]:
    """One row per plant variant x payload: the bracketed limit as the comparison shows it
    (tuner "limit"; worst_error_ratio is the replayed upper bound, an achievable value)."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"variants must be among {sorted(VARIANTS)}, got {unknown}")
    rows = []
    for variant in variants:
        for payload, limit in zip(payloads, physical_limits(task_name, payloads, VARIANTS[variant], t_u, t_end)):
            rows.append(
                {
                    "tuner": "limit",
                    "variant": variant,
                    "payload_kg": float(payload),
                    "worst_error_ratio": limit.upper,
                    "lower": limit.lower,
                    "upper": limit.upper,
                    "gap": limit.gap,
                    "converged": limit.converged,
                    "window_s": [t_u, t_end],
                    "noise_ignored": VARIANTS[variant].q_noise_std > 0 or VARIANTS[variant].dq_noise_std > 0,
                }
            )
    return rows


def format_limit(limit: Limit) -> str:
    rel = f", {limit.gap / limit.upper:.0%}" if limit.upper > 1e-3 else ""
    starts = "; ".join(
        f"{s['start']} {s['value']:.6g}{'' if s['converged'] else ' (not converged)'}" for s in limit.starts
    )
    return (
        f"{limit.payload_kg:g} kg: {limit.lower:.4g} <= limit <= {limit.upper:.4g} (gap {limit.gap:.3g}{rel}; "
        f"solver {limit.solver_value:.4g}, {'converged' if limit.converged else 'NOT converged'}: "
        f"{limit.status}, {limit.wall_s:.1f} s; lower bound {limit.lower_method})"
        + (f"\n  starts: {starts}" if len(limit.starts) > 1 else "")
    )
