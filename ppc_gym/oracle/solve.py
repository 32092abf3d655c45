"""The upper bound's solvers: IPOPT through casadi (limited-memory Hessian), then a trust-region SLP (HiGHS)
that polishes its point and decides convergence; the starts (held still, random swings)."""

from __future__ import annotations

import math
import time
import numpy as np
from ppc_gym import interrupts
from ppc_gym.oracle.problem import StartupProblem, _casadi, _torque_function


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
