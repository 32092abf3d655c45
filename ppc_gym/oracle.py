"""The physical limit of a start-up: the smallest worst |e|/w1 that *any* torque sequence within the
effort limits can reach, bracketed from above and below.

The arm starts at rest at q_d(0) while the reference is already at full speed, so every controller
lags at first. Over a start-up window (default: judged from t_u = 0.1 s to 0.4 s) this module finds

* an upper bound: a minimax trajectory optimisation, IPOPT (through casadi, limited-memory Hessian)
  then a trust-region SLP (HiGHS) that polishes its point and decides convergence (no decrease left
  within the trust region); the optimal torques are replayed through the project's `Plant` and the
  replayed worst |e|/w1 is the reported upper bound (a torque sequence that achieves it was run);
* a lower bound: the torques linearised about the optimum, their box widened by the most the true
  torques depart from that linearisation over a box of states around the start-up (sampled), one LP;
  no start-up that stays in those boxes beats it. It is cheap and loose: the widening multiplies the
  change of the inertia matrix across the box by the largest acceleration the torque box allows (a
  wrist's, thousands of rad/s^2), so on Baxter it brackets the limit only from far below.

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

from ppc_gym.plant.sim import Plant, PlantOptions

log = logging.getLogger(__name__)
T_U = 0.1  # s: errors are judged from here (the tuners' t_u) ...
T_END = 0.4  # s: ... to here
ORACLE_FORMAT = 1  # bump when the computation changes, so that cached limits are recomputed
IPOPT_TOL = 1e-9  # IPOPT's scaled NLP error (reached on light payloads; heavy ones stop at MAX_ITER)
MAX_ITER = 600  # IPOPT gets within ~1e-8 of the optimum by then on Case 1; the SLP polish finishes
SLP_TOL = 1e-7  # merit decrease a converged linearisation may still predict within its trust region
SLP_RADIUS = 0.01  # trust region of the polish, in units of w1 (x is |e|/w1 per joint and step)
VIOLATION_TOL = 1e-9  # torque-box violation (relative to the effort limit) a converged point may have
LOWER_SAMPLES = 8  # random states per step over which the relaxation's slack is taken


@dataclass
class Limit:
    """The bracketed limit of one start-up: lower <= true limit <= upper (upper: replayed)."""

    lower: float  # worst |e|/w1 no torque sequence staying in the relaxation's state boxes can beat
    upper: float  # worst |e|/w1 of the optimal torques replayed through the Plant
    solver_value: float  # chi at the optimiser's solution (before the replay)
    converged: bool  # IPOPT reported an optimal solution at its tolerance
    status: str  # IPOPT's return status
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
        self.t, self.q_d = np.asarray(t[:steps + 1], float), np.asarray(q_d[:steps + 1], float)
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
        q, n, dt, vals = self.positions(x), self.n, self.dt, []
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
        """The commands that make the plant apply `tau` (one step earlier with a command delay)."""
        tau = np.clip(tau, -self.tau_max, self.tau_max)
        return np.vstack([tau[1:], np.zeros((1, self.n))]) if self.delay else tau


def _casadi():
    try:
        import casadi
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError("the physical-limit oracle needs casadi (IPOPT): pip install 'ppc_gym[oracle]'") from None
    return casadi


def _torque_function(problem: StartupProblem):
    """tau/tau_max as a casadi function of x, with its sparse Jacobian (mjd_inverseFD)."""
    ca = _casadi()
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
            values = problem.jacobian_values(np.asarray(arg[0]).ravel())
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
            return [ca.DM((problem.torques(np.asarray(arg[0]).ravel()) / problem.tau_max).ravel())]

        def has_jac_sparsity(self, oind, iind):
            return True

        def get_jac_sparsity(self, oind, iind, symmetric):
            return pattern

        def has_jacobian(self):
            return True

        def get_jacobian(self, name, inames, onames, opts):
            self._jacobian = Jacobian(name, opts)  # casadi does not own Python callbacks: keep it alive
            return self._jacobian

    return Torque()


def solve_upper(problem: StartupProblem, tol: float = IPOPT_TOL, max_iter: int = MAX_ITER,
                x0: np.ndarray | None = None, mu_init: float = 0.1) -> dict:
    """min chi s.t. |x_kj| <= chi on the judged steps and |tau_kj| <= tau_max,j (IPOPT)."""
    ca = _casadi()
    torque = _torque_function(problem)
    z = ca.MX.sym("z", problem.nx + 1)
    x, chi = z[:problem.nx], z[problem.nx]
    idx = (problem.judged[:, None] - 1) * problem.n + np.arange(problem.n)[None, :]
    xj = x[idx.ravel().tolist()]
    g = ca.vertcat(torque(x), xj + chi, chi - xj)
    lbg = np.concatenate([-np.ones(problem.nx), np.zeros(2 * idx.size)])
    ubg = np.concatenate([np.ones(problem.nx), np.full(2 * idx.size, np.inf)])
    if problem.delay:  # the first applied torque is the plant's zero "previous command"
        lbg[:problem.n] = ubg[:problem.n] = 0.0
    # start: the arm held still at q_d(0) (feasible unless the payload outweighs the actuators)
    x0 = _hold_still(problem) if x0 is None else x0
    z0 = np.append(x0, np.abs(x0.reshape(problem.N, problem.n)[problem.judged - 1]).max())
    opts = {"ipopt": {"hessian_approximation": "limited-memory", "tol": tol, "constr_viol_tol": 1e-8,
                      "max_iter": int(max_iter), "print_level": 0, "bound_relax_factor": 0.0,
                      "mu_strategy": "adaptive", "mu_init": mu_init},
            "print_time": False}
    solver = ca.nlpsol("limit", "ipopt", {"x": z, "f": chi, "g": g}, opts)
    start = time.perf_counter()
    sol = solver(x0=z0, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    zs = np.asarray(sol["x"]).ravel()
    return {"x": zs[:problem.nx], "chi": float(zs[-1]), "status": stats["return_status"],
            "converged": bool(stats["success"]) and stats["return_status"] == "Solve_Succeeded",
            "iterations": int(stats["iter_count"]), "wall_s": time.perf_counter() - start}


def solve_slp(problem: StartupProblem, x0: np.ndarray | None = None, tol: float = 1e-9, max_iter: int = 60,
              radius: float = 1.0, penalty: float = 10.0) -> dict:
    """min chi by sequential linear programming (HiGHS) with a trust region on x and an exact L1
    penalty on torque-box violation (merit chi + penalty * violation). Each LP is the problem with
    the torques linearised at x; it is converged when an LP whose trust region is not active
    predicts no decrease of the merit (to tol) at a point within the torque box: that point then
    satisfies the KKT conditions of the nonlinear problem (its linearisation has the same ones)."""
    import scipy.sparse as sp
    from scipy.optimize import LinearConstraint, milp

    n, nx = problem.n, problem.nx
    judged = ((problem.judged[:, None] - 1) * n + np.arange(n)[None, :]).ravel()
    lo_g, hi_g = -np.ones(nx), np.ones(nx)
    if problem.delay:
        lo_g[:n] = hi_g[:n] = 0.0
    x = _hold_still(problem) if x0 is None else np.asarray(x0, float).copy()

    def evaluate(x):
        g = (problem.torques(x) / problem.tau_max).ravel()
        violation = float(np.maximum(np.maximum(g - hi_g, lo_g - g), 0.0).max())
        chi = float(np.abs(x[judged]).max())
        return g, chi, violation, chi + penalty * violation

    pick = sp.csr_matrix((np.ones(judged.size), (np.arange(judged.size), judged)), shape=(judged.size, nx))
    ones = sp.csr_matrix(np.ones((judged.size, 1)))
    path = sp.vstack([sp.hstack([pick, ones, sp.csr_matrix((judged.size, 1))]),   # x_J + d_J + chi >= 0
                      sp.hstack([-pick, ones, sp.csr_matrix((judged.size, 1))])])  # chi - x_J - d_J >= 0
    cost = np.zeros(nx + 2)
    cost[nx], cost[nx + 1] = 1.0, penalty  # chi, elastic slack sigma
    g, chi, violation, merit = evaluate(x)
    start, history, converged, status = time.perf_counter(), [], False, "max_iter"
    for it in range(1, max_iter + 1):
        J = sp.csr_matrix((problem.jacobian_values(x), (problem._jac_rows, problem._jac_cols)), shape=(nx, nx))
        # lo - sigma <= g + J d <= hi + sigma
        torque_rows = sp.hstack([J, sp.csr_matrix((nx, 1)), sp.csr_matrix(np.ones((nx, 1)))])
        torque_rows_neg = sp.hstack([J, sp.csr_matrix((nx, 1)), -sp.csr_matrix(np.ones((nx, 1)))])
        constraints = [LinearConstraint(torque_rows, lo_g - g, np.inf), LinearConstraint(torque_rows_neg, -np.inf, hi_g - g),
                       LinearConstraint(path, np.concatenate([-x[judged], x[judged]]), np.inf)]
        bounds_lo = np.concatenate([np.full(nx, -radius), [0.0, 0.0]])
        bounds_hi = np.concatenate([np.full(nx, radius), [np.inf, np.inf]])
        from scipy.optimize import Bounds

        res = milp(cost, constraints=constraints, bounds=Bounds(bounds_lo, bounds_hi))
        if res.x is None:
            status = f"LP failed: {res.message}"
            break
        d, predicted = res.x[:nx], merit - float(res.fun)
        boundary = np.abs(d).max() >= radius * (1 - 1e-6)
        if predicted <= tol and violation <= VIOLATION_TOL:  # no descent within the trust region
            converged, status = True, "converged"
            break
        g_new, chi_new, violation_new, merit_new = evaluate(x + d)
        ratio = (merit - merit_new) / predicted if predicted > 0 else 0.0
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
    return {"x": x, "chi": chi, "violation": violation, "status": status, "converged": converged,
            "iterations": it, "predicted_decrease": predicted, "radius": radius, "wall_s": time.perf_counter() - start, "history": history}


def _hold_still(problem: StartupProblem) -> np.ndarray:
    """x of the arm held at q_d(0) throughout: a start the torques can follow unless the payload
    outweighs the actuators."""
    return ((problem.q_d[:1] - problem.q_d[1:]) / problem.w1).ravel()


# ----- replay: the proof of achievability -------------------------------------------------------------
def replay(plant: Plant, tau_cmd: np.ndarray, q_d: np.ndarray, w1: np.ndarray, payload_kg: float,
           judged: np.ndarray) -> np.ndarray:
    """Worst |e_j|/w1_j per joint over the judged steps when the commands run from rest at q_d(0)."""
    plant.reset(q_d[0], payload_kg=payload_kg)
    q = [plant.measure()[0]] if plant.options.q_noise_std == 0 else None
    if q is None:
        raise ValueError("replay needs a noise-free plant (q_noise_std = 0)")
    for cmd in tau_cmd:
        plant.step(cmd)
        q.append(plant.data.qpos[plant.qpos_adr].copy())
    e = np.abs(np.asarray(q) - q_d[:len(q)]) / w1
    return e[judged].max(axis=0)


# ----- lower bound: a linear relaxation around the optimum ---------------------------------------------
def _split_dynamics(problem: StartupProblem, q: np.ndarray, v: np.ndarray, a: np.ndarray):
    """f(q, v, a) = Ma(q) a + h(q, v) at one state: (Ma, f) from n + 1 discrete inverse dynamics."""
    m, d, n, dof = problem.model, problem.data, problem.n, problem.dof_adr
    d.qpos[problem.qpos_adr], d.qvel[dof] = q, v
    d.qacc[:] = 0.0
    d.qacc[dof] = a
    mujoco.mj_inverse(m, d)
    f = d.qfrc_inverse[dof].copy()
    Ma = np.empty((n, n))
    for i in range(n):
        d.qacc[dof[i]] += 1.0
        mujoco.mj_inverse(m, d)
        Ma[:, i] = d.qfrc_inverse[dof] - f
        d.qacc[dof[i]] -= 1.0
    return Ma, f


def relaxation_slack(problem: StartupProblem, x_opt: np.ndarray, bound: float, samples: int,
                     seed: int = 0) -> np.ndarray:
    """(N, n): per step, the most the torque can depart from its linearisation at the optimum over a box
    of states, sum_i |Ma(q) - Ma_k|_ji 2 A_i (A: the largest acceleration the torque box allows at the
    optimum) plus the largest remainder at the optimal acceleration. The box is q_d,k +- bound w1 on
    judged steps (where every start-up as good as `bound` is), the optimal q_k +- max(bound, 1) w1
    before (an assumption: nothing bounds the error there) and the optimal v_k +- half a rad/s
    (also an assumption); `samples` random states per step."""
    rng = np.random.default_rng(seed)
    qs = problem.positions(x_opt)  # q_{-1}..q_N
    nv, sel = problem.model.nv, np.ix_(problem.dof_adr, problem.dof_adr)
    dq, dv = np.zeros((nv, nv)), np.zeros((nv, nv))
    judged, reach = set(problem.judged.tolist()), bound * problem.w1
    reach_before = max(bound, 1.0) * problem.w1  # before t_u nothing bounds the error: a w1-wide box
    slack, a_max = np.zeros((problem.N, problem.n)), np.zeros(problem.n)
    parts = []
    for k in range(problem.N):
        problem._state(qs, k)
        q, v = problem.data.qpos[problem.qpos_adr].copy(), problem.data.qvel[problem.dof_adr].copy()
        a = problem.data.qacc[problem.dof_adr].copy()
        mujoco.mjd_inverseFD(problem.model, problem.data, 1e-6, 0, dq, dv, None, None, None, None, None)
        Fq, Fv = dq.T[sel], dv.T[sel]
        Ma0, f0 = _split_dynamics(problem, q, v, a)
        Minv = np.linalg.inv(Ma0)
        a_max = np.maximum(a_max, np.abs(Minv @ (f0 - Ma0 @ a)) + np.abs(Minv) @ problem.tau_max)
        centre = problem.q_d[k] if k in judged else q
        dMa, rest = np.zeros_like(Ma0), np.zeros(problem.n)
        r = reach if k in judged else reach_before
        for qi, vi in zip(rng.uniform(centre - r, centre + r, (samples, problem.n)),
                          rng.uniform(v - 0.5, v + 0.5, (samples, problem.n))):
            Ma, f = _split_dynamics(problem, qi, vi, a)
            dMa = np.maximum(dMa, np.abs(Ma - Ma0))
            rest = np.maximum(rest, np.abs(f - f0 - Fq @ (qi - q) - Fv @ (vi - v)))
        parts.append((dMa, rest))
    for k, (dMa, rest) in enumerate(parts):
        slack[k] = dMa @ (2.0 * a_max) + rest
    return slack


def lower_bound(problem: StartupProblem, x_opt: np.ndarray, bound: float, samples: int = LOWER_SAMPLES,
                seed: int = 0) -> float:
    """min chi over start-ups whose torques lie within their linearisation at the optimum widened by
    the relaxation's slack, and whose states stay in its boxes (an LP, HiGHS): every start-up in the
    boxes that keeps the torque box satisfies these constraints, so none does better than this."""
    import scipy.sparse as sp
    from scipy.optimize import Bounds, LinearConstraint, milp

    n, nx = problem.n, problem.nx
    slack = (relaxation_slack(problem, x_opt, bound, samples, seed) / problem.tau_max).ravel()
    g = (problem.torques(x_opt) / problem.tau_max).ravel()
    J = sp.csr_matrix((problem.jacobian_values(x_opt), (problem._jac_rows, problem._jac_cols)), shape=(nx, nx))
    lo, hi = -np.ones(nx), np.ones(nx)
    if problem.delay:
        lo[:n] = hi[:n] = 0.0
    judged = ((problem.judged[:, None] - 1) * n + np.arange(n)[None, :]).ravel()
    centre = x_opt.copy()
    centre[judged] = 0.0  # the boxes: about q_d on judged steps, about the optimum before
    pick = sp.csr_matrix((np.ones(judged.size), (np.arange(judged.size), judged)), shape=(judged.size, nx))
    chi = sp.csr_matrix(np.ones((judged.size, 1)))
    A = sp.vstack([sp.hstack([J, sp.csr_matrix((nx, 1))]), sp.hstack([pick, chi]), sp.hstack([-pick, chi])]).tocsr()
    d_lo, d_hi = lo - slack - g, hi + slack - g  # the rows hold J d with d = x - x_opt
    path = np.concatenate([-x_opt[judged], x_opt[judged]])
    cost = np.zeros(nx + 1)
    cost[-1] = 1.0
    width = np.full(nx, max(bound, 1.0))
    width[judged] = bound
    box = Bounds(np.r_[centre - width - x_opt, 0.0], np.r_[centre + width - x_opt, np.inf])
    res = milp(cost, constraints=[LinearConstraint(A, np.concatenate([d_lo, path]),
                                                   np.concatenate([d_hi, np.full(path.size, np.inf)]))], bounds=box)
    if res.x is None:
        raise RuntimeError(f"lower-bound LP failed: {res.message}")
    return float(res.x[-1])


# ----- the limit ------------------------------------------------------------------------------------
def limit_on_plant(make_plant: Callable[[], Plant], t: np.ndarray, q_d: np.ndarray, w1, payload_kg: float = 0.0,
                   t_u: float = T_U, t_end: float = T_END, tol: float = IPOPT_TOL) -> Limit:
    """The bracketed start-up limit on plants made by `make_plant` (one for the inverse dynamics, a
    fresh one for the replay), for the reference rows (t, q_d) and bounds w1."""
    _check_window(t_u, t_end)
    plant = make_plant()
    noisy = plant.options.q_noise_std > 0 or plant.options.dq_noise_std > 0
    plant.reset(q_d[0], payload_kg=payload_kg)
    problem = StartupProblem(plant, t, q_d, w1, t_u, t_end)
    start = time.perf_counter()
    ipopt = solve_upper(problem, tol=tol)
    if ipopt["status"] not in ("Solve_Succeeded", "Maximum_Iterations_Exceeded"):
        # IPOPT lost its way (restoration or infeasibility detected); again from where it stopped
        ipopt = solve_upper(problem, tol=tol, x0=ipopt["x"], mu_init=1e-4)
    log.info("IPOPT: chi %.6f, %s after %d it, %.1f s", ipopt["chi"], ipopt["status"], ipopt["iterations"],
             ipopt["wall_s"])
    # IPOPT's limited-memory Hessian stalls short of its tolerance on heavy payloads; a trust-region
    # SLP from its point polishes it and decides convergence (no descent left within the region).
    upper = solve_slp(problem, ipopt["x"], tol=SLP_TOL, radius=SLP_RADIUS, max_iter=40)
    tau_cmd = problem.commands(problem.torques(upper["x"]))
    fresh = make_plant()
    if noisy:  # the limit is the noise-free one: replay on the same plant without encoder noise
        fresh = Plant(fresh.model, fresh.joint_names, replace(fresh.options, q_noise_std=0.0, dq_noise_std=0.0))
    replayed = replay(fresh, tau_cmd, problem.q_d, problem.w1, payload_kg, problem.judged)
    log.info("SLP: chi %.6f, %s after %d it, %.1f s; replayed %.6f", upper["chi"], upper["status"],
             upper["iterations"], upper["wall_s"], replayed.max())
    lower = lower_bound(problem, upper["x"], float(replayed.max()))
    log.info("lower bound %.6f after %.1f s in all", lower, time.perf_counter() - start)
    status = (f"IPOPT {ipopt['status']} after {ipopt['iterations']} it; "
              f"SLP {upper['status']} after {upper['iterations']} it")
    return Limit(lower=lower, upper=float(replayed.max()), solver_value=upper["chi"], converged=upper["converged"],
                 status=status, iterations=ipopt["iterations"] + upper["iterations"],
                 wall_s=time.perf_counter() - start, t_u=float(t_u), t_end=float(t_end), payload_kg=float(payload_kg),
                 joints=list(plant.joint_names), upper_per_joint=replayed.tolist(),
                 predicted_decrease=float(upper["predicted_decrease"]), tau_cmd=tau_cmd, noise_ignored=noisy)


def _check_window(t_u: float, t_end: float) -> None:
    from ppc_gym.checks import number

    number(t_u, "t_u (s)", low=0.0)
    number(t_end, "t_end (s)", low=0.0, low_open=True)
    if t_end <= t_u:
        raise ValueError(f"t_end must exceed t_u: the window [t_u, t_end] is where errors are judged; "
                         f"got t_u={t_u}, t_end={t_end}")


def physical_limit(task, payload_kg: float | None = None, options: PlantOptions | None = None, t_u: float = T_U,
                   t_end: float = T_END, use_cache: bool = True) -> Limit:
    """The bracketed start-up limit of a task (a Task or its name) at a payload on a plant variant
    (command delay included; encoder noise is left out), cached on disk."""
    from ppc_gym.experiment import make_plant
    from ppc_gym.tasks import Task, load_task

    task = task if isinstance(task, Task) else load_task(task)
    payload = task.payload_kg if payload_kg is None else float(payload_kg)
    options = replace(options or PlantOptions(), q_noise_std=0.0, dq_noise_std=0.0)
    dt = make_plant(task, options).dt
    ref = task.reference(dt)
    w1 = task.w1(dt)

    def compute() -> Limit:
        return limit_on_plant(lambda: make_plant(task, options), ref.t, ref.q, w1, payload, t_u, t_end)

    if not use_cache:
        return compute()
    key = cache_key(task, payload, options, t_u, t_end, ref.q[:int(round(t_end / dt)) + 1], w1, dt)
    return _cached(cache_path(task, key), key, compute)


# ----- the disk cache --------------------------------------------------------------------------------
def cache_key(task, payload_kg: float, options: PlantOptions, t_u: float, t_end: float, q_d: np.ndarray,
              w1: np.ndarray, dt: float) -> str:
    """A hash of everything the limit depends on: model file, joints, reference rows, w1, payload,
    plant options, window, solver settings and this module's format."""
    from ppc_gym.data import data_file

    blob = {"format": ORACLE_FORMAT, "model_sha256": hashlib.sha256(data_file("assets", task.model).read_bytes()).hexdigest(),
            "joints": list(task.joints), "q_d_sha256": hashlib.sha256(np.ascontiguousarray(q_d).tobytes()).hexdigest(),
            "w1": np.asarray(w1, float).tolist(), "payload_kg": float(payload_kg), "options": asdict(options),
            "t_u": float(t_u), "t_end": float(t_end), "dt": float(dt), "tol": [IPOPT_TOL, SLP_TOL, SLP_RADIUS],
            "lower_samples": LOWER_SAMPLES}
    return hashlib.sha256(json.dumps(blob, sort_keys=True).encode()).hexdigest()[:20]


def cache_path(task, key: str) -> Path:
    from ppc_gym.planning.pipeline import cache_dir

    return cache_dir() / "oracle" / f"{task.id}_{key}.json"


def _cached(path: Path, key: str, compute: Callable[[], Limit]) -> Limit:
    """The entry at path when it is whole and made for `key`, else computed and written atomically
    (under a lock, so that parallel callers compute it once)."""
    from filelock import FileLock

    from ppc_gym.atomic import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{path}.lock"):
        found = _read_entry(path, key)
        if found is not None:
            return found
        limit = compute()
        entry = {"key": key, "summary": limit.summary(), "tau_cmd": limit.tau_cmd.tolist()}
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


# ----- rows for the tuner comparison -------------------------------------------------------------------
def limit_rows(task_name: str, payloads, variants, t_u: float = T_U, t_end: float = T_END) -> list[dict]:
    """One row per plant variant x payload: the bracketed limit as the comparison shows it
    (tuner "limit"; worst_error_ratio is the replayed upper bound, an achievable value)."""
    from ppc_gym.comparison import VARIANTS

    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"variants must be among {sorted(VARIANTS)}, got {unknown}")
    rows = []
    for variant in variants:
        for payload in payloads:
            limit = physical_limit(task_name, payload, VARIANTS[variant], t_u, t_end)
            rows.append({"tuner": "limit", "variant": variant, "payload_kg": float(payload),
                         "worst_error_ratio": limit.upper, "lower": limit.lower, "upper": limit.upper,
                         "gap": limit.gap, "converged": limit.converged, "window_s": [t_u, t_end],
                         "noise_ignored": limit.noise_ignored})
    return rows


def format_limit(limit: Limit) -> str:
    rel = f", {limit.gap / limit.upper:.0%}" if limit.upper > 1e-3 else ""
    return (f"{limit.payload_kg:g} kg: {limit.lower:.4g} <= limit <= {limit.upper:.4g} (gap {limit.gap:.3g}{rel}; "
            f"solver {limit.solver_value:.4g}, {'converged' if limit.converged else 'NOT converged'}: "
            f"{limit.status}, {limit.wall_s:.1f} s)")
