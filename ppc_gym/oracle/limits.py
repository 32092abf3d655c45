"""The limit: one start-up on given plants (`limit_on_plant`), a task's at one payload (`physical_limit`)
and at several, each warm from the last (`physical_limits`)."""

from __future__ import annotations

import logging
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from ppc_gym.checks import number
from ppc_gym.design import T_END, T_U  # the judged window [t_u, t_end], s
from ppc_gym.experiment import make_plant
from ppc_gym.oracle.bounds import lower_bound, replay_errors
from ppc_gym.oracle.cache import _cached, _nearest_cached, cache_key, cache_path
from ppc_gym.oracle.problem import Limit, StartupProblem
from ppc_gym.oracle.solve import (
    IPOPT_TOL,
    SLP_MAX_ITER,
    SLP_RADIUS,
    SLP_TOL,
    WARM_MAX_ITER,
    _random_start,
    solve_slp,
    solve_upper,
)
from ppc_gym.plant.sim import Plant, PlantOptions
from ppc_gym.tasks import Task, load_task

log = logging.getLogger(__name__)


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
    e = replay_errors(make_plant(task, options), limit.tau_cmd, ref.q, w1, limit.payload_kg)
    return e[1:].ravel()
