"""The proof of achievability (the optimal torques replayed through the Plant) and the lower bound, exact
where the discrete dynamics are affine and the problem a linear program."""

from __future__ import annotations

import mujoco
import numpy as np
from ppc_gym.plant.sim import Plant
from ppc_gym.oracle.problem import StartupProblem
from ppc_gym.oracle.solve import _hold_still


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
