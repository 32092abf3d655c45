"""Joint-space planning with OMPL (RRT by default) on the FCL collision world.

Every state the planner checks has its clearance computed once and cached (docs/method.md, "The bound search",
step 1): the Monte Carlo bounds take their closest configuration q_c from that cache, with no new checks.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ppc_gym.planning.collision import CollisionWorld
from ppc_gym.planning.settings import PlannerSettings

PLANNERS = {"rrt": og.RRT, "rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar}


class PlanningError(RuntimeError):
    """The planner could not start or found no path; the message names the cause."""


class EndpointError(PlanningError, ValueError):
    """A start or goal that cannot be planned from (outside the limits, in collision): bad input."""


@dataclass
class ClearanceCache:
    """Clearance of every configuration the planner checked, in check order."""

    q: list = field(default_factory=list)
    d: list = field(default_factory=list)

    def add(self, q: np.ndarray, d: float) -> None:
        self.q.append(q)
        self.d.append(d)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.q[0]) if self.q else 0
        return np.asarray(self.q, dtype=float).reshape(-1, n), np.asarray(self.d, dtype=float)

    def __len__(self) -> int:
        return len(self.d)


@dataclass
class PlanResult:
    path: np.ndarray  # (K, n) waypoints, start and goal included
    cache: ClearanceCache
    planning_time_s: float
    simplified: bool
    raw_waypoints: int
    settings: PlannerSettings

    def path_clearance(self, world: CollisionWorld, step: float = 0.01) -> float:
        """Smallest clearance along the straight-line interpolation of the path."""
        return float(world.min_distances(interpolate(self.path, step)).min())


def interpolate(path: np.ndarray, step: float) -> np.ndarray:
    """Waypoints joined by straight segments, sampled at most `step` rad apart (max-norm)."""
    path = np.asarray(path, dtype=float)
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        k = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        s = np.linspace(0.0, 1.0, k + 1)[1:, None]
        out.append(a + s * (b - a))
    return np.concatenate(out)


def check_endpoint(world: CollisionWorld, q, what: str, margin: float) -> np.ndarray:
    """A start or goal configuration, or a PlanningError naming the joint or the link and obstacle."""
    q = np.asarray(q, dtype=float)
    if q.shape != (len(world.joints),):
        raise EndpointError(f"{what} needs {len(world.joints)} joint values ({world.joints}), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise EndpointError(f"{what} must be finite, got {q.tolist()}")
    bad = world.out_of_limits(q)
    if bad:
        raise EndpointError(f"{what} is out of the joint limits: {'; '.join(bad)}")
    contact = world.closest(q)
    if contact.distance < margin:
        state = "in collision" if contact.distance <= 0 else f"closer than the margin {margin} m"
        raise EndpointError(
            f"{what} is {state}: link {contact.link!r} is {contact.distance:.4f} m from obstacle {contact.obstacle!r}"
        )
    return q


class Planner:
    """OMPL geometric planner in the joint box of a CollisionWorld, validity = clearance >= margin.

    OMPL's seed holds only for the first plan of a process; `plan_reproducibly` plans later
    ones in a fresh process."""

    def __init__(self, world: CollisionWorld, settings: PlannerSettings | None = None):
        self.world = world
        self.settings = settings or PlannerSettings()
        self.n = len(world.joints)

    def _space(self, start, goal):
        """OMPL's joint box: each joint's range; a joint without limits gets a half turn of room on
        either side of its start and goal (OMPL samples a finite box)."""
        space = ob.RealVectorStateSpace(self.n)
        bounds = ob.RealVectorBounds(self.n)
        ends = np.stack([start, goal])
        lower = np.where(np.isfinite(self.world.lower), self.world.lower, ends.min(axis=0) - np.pi)
        upper = np.where(np.isfinite(self.world.upper), self.world.upper, ends.max(axis=0) + np.pi)
        for j in range(self.n):
            bounds.setLow(j, float(lower[j]))
            bounds.setHigh(j, float(upper[j]))
        space.setBounds(bounds)
        return space

    def _state(self, space, q):
        s = space.allocState()
        for j, v in enumerate(q):
            s[j] = float(v)
        return s

    def plan(self, start, goal) -> PlanResult:
        st = self.settings
        start = check_endpoint(self.world, start, "start", st.margin)
        goal = check_endpoint(self.world, goal, "goal", st.margin)
        if np.array_equal(start, goal):  # no path to plan: a reference of one waypoint cannot be timed
            raise EndpointError(
                f"start and goal are the same configuration ({np.asarray(start).tolist()}): nothing to plan; "
                "give a goal other than the start"
            )
        global _RNG_STARTED
        if not _RNG_STARTED:
            ou.RNG.setSeed(int(st.seed) + 1)  # OMPL treats seed 0 as "no seed"
            _RNG_STARTED = True
        ou.setLogLevel(ou.LOG_ERROR)
        space = self._space(start, goal)
        setup = og.SimpleSetup(space)
        cache = ClearanceCache()
        n, world, margin = self.n, self.world, st.margin

        def valid(state) -> bool:
            q = np.fromiter((state[j] for j in range(n)), float, n)
            d = world.min_distance(q)
            cache.add(q, d)
            return d >= margin

        setup.setStateValidityChecker(valid)
        si = setup.getSpaceInformation()
        si.setStateValidityCheckingResolution(st.resolution)
        planner = PLANNERS[st.algorithm.lower()](si)
        if st.range > 0:
            planner.setRange(st.range)
        if hasattr(planner, "setGoalBias"):
            planner.setGoalBias(st.goal_bias)
        setup.setPlanner(planner)
        setup.setStartAndGoalStates(self._state(space, start), self._state(space, goal))
        t0 = time.perf_counter()
        clock = _SafetyNet(st.time_limit_s, t0)
        budget = st.max_checks
        # the search stops on a count of states checked (evaluated by OMPL once per iteration), so
        # where it stops does not depend on the machine; the clock only aborts, and an abort is an error
        status = setup.solve(ob.PlannerTerminationCondition(lambda: len(cache) >= budget or clock.out()))
        if not (status and setup.haveExactSolutionPath()):
            if clock.tripped:
                raise PlanningError(
                    f"{st.algorithm} was stopped by the wall-clock safety net planner.time_limit_s = "
                    f"{st.time_limit_s} s after {len(cache)} of its {budget} states (planner.max_checks), "
                    "before it found a path from start to goal: the machine is too slow or too busy for this "
                    "budget; raise planner.time_limit_s (the path does not depend on it)"
                )
            raise PlanningError(
                f"{st.algorithm} found no path from start to goal in {len(cache)} states checked "
                f"(planner.max_checks = {budget}; status: {status}); raise planner.max_checks "
                f"or lower planner.margin"
            )
        raw = setup.getSolutionPath().getStateCount()
        solution = setup.getSolutionPath()
        if st.simplify_steps > 0:
            simplify(og.PathSimplifier(si), solution, st.simplify_steps, clock, st)
        elapsed = time.perf_counter() - t0
        path = self._waypoints(solution)
        path[0], path[-1] = start, goal  # exact endpoints (OMPL copies them through doubles anyway)
        path = path[np.r_[True, np.abs(np.diff(path, axis=0)).max(axis=1) > 0]]  # a waypoint repeated is one
        return PlanResult(
            path=path,
            cache=cache,
            planning_time_s=elapsed,
            simplified=st.simplify_steps > 0,
            raw_waypoints=raw,
            settings=st,
        )

    def _waypoints(self, path) -> np.ndarray:
        return np.array([[path.getState(i)[j] for j in range(self.n)] for i in range(path.getStateCount())])


class _SafetyNet:
    """The wall-clock limit of a plan: `out()` is True (and stays so) once it has run out."""

    def __init__(self, limit_s: float, t0: float):
        self.deadline, self.tripped = t0 + limit_s, False

    def out(self) -> bool:
        self.tripped = self.tripped or time.perf_counter() > self.deadline
        return self.tripped


SIMPLIFY_ROUNDS = 3  # reduce-vertices and shortcut rounds of a simplification


def simplify(simplifier, path, steps: int, clock: _SafetyNet, st: PlannerSettings) -> None:
    """Shorten a solution path in place by a fixed amount of work, never by time: SIMPLIFY_ROUNDS
    rounds of `steps` vertex-reduction and `steps` partial-shortcut attempts (OMPL's own
    simplification, less its clock and its B-spline smoothing), then close vertices collapsed. Each
    attempt draws from OMPL's seeded generator and checks its motion with the validity checker, so
    the result depends on the path and the seed only. Past the safety net: a PlanningError."""
    for _ in range(SIMPLIFY_ROUNDS):
        changed = simplifier.reduceVertices(path, steps, steps)
        changed = simplifier.partialShortcutPath(path, steps, steps) or changed
        if clock.out():
            raise PlanningError(
                f"path simplification was stopped by the wall-clock safety net planner.time_limit_s = "
                f"{st.time_limit_s} s: the machine is too slow or too busy; raise planner.time_limit_s "
                "(the path does not depend on it) or lower planner.simplify_steps"
            )
        if not changed:
            break
    simplifier.collapseCloseVertices(path, steps, steps)


_RNG_STARTED = False  # OMPL ignores a new seed once its generator has been used in a process


def plan_reproducibly(scene, joints, start, goal, settings: PlannerSettings) -> PlanResult:
    """Plan with settings.seed honoured: in this process the first time, later in a fresh
    (spawned) process, since OMPL's seed can be set only before its first random number."""
    if not _RNG_STARTED:
        return plan_in_process(scene, joints, start, goal, settings)  # Planner.plan seeds OMPL

    with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:
        return pool.submit(plan_in_process, scene, joints, start, goal, settings).result()


def plan_in_process(scene, joints, start, goal, settings: PlannerSettings) -> PlanResult:
    """Plan in this process (settings.seed holds only in a process whose OMPL has drawn no number yet)."""
    from ppc_gym.planning.mj_collision import collision_world

    world = collision_world(settings.collision, scene, joints)
    return Planner(world, settings).plan(start, goal)
