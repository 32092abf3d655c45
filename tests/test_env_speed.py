"""The env's fast path gives the numbers of its plain one: the compiled per-step accounting and the
clearance that asks FCL only about links that may come closer, against the numpy statement and FCL
at every decision (env.fast = False). Speed itself is measured by `python -m ppc_gym.bench`."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ppc_gym  # noqa: F401  (registers the ids)

_accounting = pytest.importorskip("ppc_gym.envs._accounting")

EPISODES = {  # id, kwargs, action noise (None: uniform in [-1.3, 1.3], so some are clipped or projected)
    "case1_uniform": (
        "BaxterFreeSinePPC-v0",
        {"duration_s": 1.5, "terminate_on_domain_violation": False, "terminate_on_bound": False},
        None,
    ),
    "case1_near_gains": (
        "BaxterFreeSinePPC-v0",
        {"duration_s": 2.0, "terminate_on_domain_violation": False, "halt_limit": 0.5, "effort_weight": 0.3},
        0.1,
    ),
    "case1_terminates": ("BaxterFreeSinePPC-v0", {"duration_s": 1.0}, None),
    "shelf_interval_17": (
        "BaxterShelfPPC-v0",
        {
            "duration_s": 2.0,
            "decision_interval": 17,
            "terminate_on_domain_violation": False,
            "terminate_on_bound": False,
            "payload_range": (0.0, 2.0),
        },
        None,
    ),
    "shelf_one_decision": ("BaxterShelfPPC-v0", {"decision": "episode", "duration_s": 3.0}, 0.05),
}


def _episode(env_id: str, kwargs: dict, noise, fast: bool, seed: int = 3) -> list[tuple]:
    env = gym.make(env_id, **kwargs).unwrapped
    env.fast = fast
    rng = np.random.default_rng(seed)
    base = env.gains_to_action(**env.initial_gains)
    obs, info = env.reset(seed=seed)
    steps, done = [(obs, 0.0, False, False, info)], False
    while not done:
        action = rng.uniform(-1.3, 1.3, base.shape) if noise is None else base + rng.normal(0.0, noise, base.shape)
        obs, reward, terminated, truncated, info = env.step(action)
        steps.append((obs, reward, terminated, truncated, info))
        done = terminated or truncated
    return steps


def _assert_same(fast, plain, where: str) -> None:
    """Equal to 1e-12 relative for floats (they are in fact bit-identical), exactly for the rest."""
    if isinstance(plain, dict):
        assert fast.keys() == plain.keys(), where
        for key in plain:
            _assert_same(fast[key], plain[key], f"{where}[{key!r}]")
    elif isinstance(plain, tuple):  # a step: (obs, reward, terminated, truncated, info)
        assert isinstance(fast, tuple) and len(fast) == len(plain), where
        for i, (f, p) in enumerate(zip(fast, plain)):
            _assert_same(f, p, f"{where}[{i}]")
    elif isinstance(plain, (list, tuple, np.ndarray)) and np.asarray(plain).dtype.kind in "fc":
        np.testing.assert_allclose(np.asarray(fast), np.asarray(plain), rtol=1e-12, atol=0.0, err_msg=where)
        assert np.asarray(fast).dtype == np.asarray(plain).dtype, where
    elif isinstance(plain, (list, tuple, np.ndarray)):
        assert np.array_equal(np.asarray(fast), np.asarray(plain)), where
    elif isinstance(plain, float):
        assert fast == pytest.approx(plain, rel=1e-12, abs=0.0), where
    else:
        assert fast == plain, where


@pytest.mark.parametrize("name", sorted(EPISODES))
def test_fast_path_gives_the_plain_paths_rewards_observations_costs_and_infos(name):
    env_id, kwargs, noise = EPISODES[name]
    fast, plain = _episode(env_id, kwargs, noise, True), _episode(env_id, kwargs, noise, False)
    assert len(fast) == len(plain)
    for i, (f, p) in enumerate(zip(fast, plain)):
        _assert_same(f, p, f"{name} step {i}")
    assert any(s[4]["cost"] for s in plain) or name == "shelf_one_decision"  # costs were counted, not all 0


@pytest.mark.parametrize("compiled_skip", [True, False])
def test_clearance_skipping_links_gives_the_running_minimum_of_fcl_distances(compiled_skip):
    """Random walks of small and large joint steps on the shelf: running_min equals the running
    minimum of world.min_distance at every configuration, while asking FCL about fewer links
    (the skip tests compiled, and in numpy as where the obstacles are no model geoms)."""
    env = gym.make("BaxterShelfPPC-v0").unwrapped
    clearance, plant = env.clearance, env.plant
    if not compiled_skip:
        clearance._pairs = None
    rng = np.random.default_rng(0)
    low, high = clearance.world.lower, clearance.world.upper
    asked, counting = [], [False]
    original = clearance.world.link_clearance  # FCL's query of one link, as running_min asks it
    clearance.world.link_clearance = lambda i: (asked.append(i) if counting[0] else None) or original(i)
    asked_at = {}
    for step in (0.002, 0.02, 0.2):
        asked.clear()
        q, current, expected = env.reference.q[0].copy(), None, None
        for _ in range(60):
            q = np.clip(q + rng.normal(0.0, step, q.size), low, high)
            plant.data.qpos[plant.qpos_adr] = q
            now = clearance.world.min_distance(q)
            expected = now if expected is None else min(expected, now)
            counting[0] = True
            current = clearance.running_min(current)
            counting[0] = False
            assert current == expected
        asked_at[step] = len(asked) / (60 * len(clearance.world.links))
    assert 0 < asked_at[0.002] < 0.3, asked_at  # small moves (a decision's) ask about few links


@pytest.mark.parametrize("env_id", ["BaxterShelfPPC-v0", "BaxterFreeSinePPC-v0"])
def test_link_clearance_is_link_distances_value(env_id):
    """CollisionWorld.link_clearance (the env's query: planes farther than the minimum so far skipped)
    gives link_distance's distance, bit for bit, at random configurations (some near the floor)."""
    world = gym.make(env_id).unwrapped.clearance.world
    rng = np.random.default_rng(2)
    for _ in range(150):
        world.pose(rng.uniform(world.lower, world.upper))
        for i in range(len(world.links)):
            assert world.link_clearance(i) == world.link_distance(i)[0]


def test_link_distance_falls_no_faster_than_its_reach_and_forward_kinematics_bounds():
    """The two bounds running_min skips links with hold on random configuration pairs."""
    env = gym.make("BaxterShelfPPC-v0").unwrapped
    clearance = env.clearance
    world = clearance.world
    rng = np.random.default_rng(1)
    for _ in range(100):
        q1 = rng.uniform(world.lower, world.upper)
        q2 = np.clip(q1 + rng.normal(0.0, 0.1, q1.size), world.lower, world.upper)
        d1, d2 = (np.array(list(world.link_distances(q).values())) for q in (q1, q2))
        world.pose(q1)
        clearance._ref_x = world.data.geom_xpos[world.link_geoms].copy()
        clearance._ref_r = world.data.geom_xmat[world.link_geoms].copy()
        moved = clearance._moved(q2)
        free = d1 > 0
        assert np.all(d2[free] >= d1[free] - moved[free] - 1e-6)
        assert np.all(d2[free] >= d1[free] - (clearance._reach @ np.abs(q2 - q1))[free] - 1e-6)


@pytest.mark.parametrize("n", [1, 5, 7, 8, 9, 17, 50, 127, 128, 129, 300, 1000, 10001])
def test_pairwise_sum_is_numpys_sum(n):
    rng = np.random.default_rng(n)
    a = rng.normal(size=2 * n) * 10.0 ** rng.uniform(-6, 6, size=2 * n)
    assert _accounting.pairwise_sum(a, 0, n) == np.sum(a[:n])
    assert _accounting.pairwise_sum(a, n, n) == np.sum(a[n:])


def test_to_action_and_to_gains_of_stacked_gains_are_the_per_gain_statements():
    """GainSpace.to_action and to_gains work on the three gains as one array; _coord and value per
    gain are their statements."""
    from ppc_gym.envs.gains import GAINS, GainSpace

    rng = np.random.default_rng(0)
    for n in (1, 3, 7):
        space = GainSpace(n, a_range=(0.5, 50.0), w2_range=[(0.1 + j, 9.0 + j) for j in range(n)])
        for _ in range(200):
            gains = {g: np.exp(rng.uniform(-3.0, 7.0, n)) for g in GAINS}  # inside and outside the ranges
            gains["c"] = float(gains["c"][0])  # a scalar for every joint
            statement = np.concatenate(
                [space._coord(g, np.clip(np.broadcast_to(gains[g], (n,)), *space.ranges[g].T)) for g in GAINS]
            )
            assert np.array_equal(space.to_action(gains), statement)
            x = rng.uniform(-1.0, 1.0, 3 * n)
            for i, (g, value) in enumerate(space.to_gains(x).items()):
                assert np.array_equal(value, space.value(g, x[i * n : (i + 1) * n]))


@pytest.mark.parametrize("kind", ["float32", "int", "list"])
def test_fast_path_takes_float32_integer_and_list_actions_as_the_plain_checks_do(kind):
    """SB3's float32 actions go the compiled way (PPCTrackingEnv._decide_code), and so do integer
    arrays and lists, made float64 first as the plain checks make them: the same steps as the plain
    path, pickled byte for byte."""
    import pickle

    def episode(fast: bool) -> bytes:
        env = gym.make("BaxterFreeSinePPC-v0", duration_s=0.6, terminate_on_domain_violation=False).unwrapped
        env.fast = fast
        rng = np.random.default_rng(5)
        steps, done = [env.reset(seed=5)], False
        while not done:
            x = rng.uniform(-1.3, 1.3, 3 * env.n)
            action = {"float32": x.astype(np.float32), "int": np.rint(x).astype(int), "list": x.tolist()}[kind]
            steps.append(env.step(action))
            done = steps[-1][2] or steps[-1][3]
        return pickle.dumps(steps)

    assert episode(True) == episode(False)


def test_fast_path_rejects_a_non_finite_action_as_the_plain_one_does():
    env = gym.make("BaxterFreeSinePPC-v0", duration_s=0.2).unwrapped
    assert env.fast
    env.reset(seed=0)
    action = np.zeros(3 * env.n, dtype=np.float32)
    action[4] = np.nan
    with pytest.raises(ValueError, match=r"action entries \[4\] are not finite"):
        env.step(action)
    env.step(np.zeros(3 * env.n))  # nothing changed: the episode goes on


def test_step_as_one_compiled_decision_gives_the_three_parts_steps():
    """step() runs a decision as one compiled call (_step_fused); a vector env runs it as _begin_step,
    _run and _end_step: the same steps, pickled byte for byte, projections and clipped actions among
    them, and the fused call did run."""
    import pickle

    def episode(fused: bool) -> tuple[bytes, int]:
        env = gym.make("BaxterShelfPPC-v0", duration_s=1.5, terminate_on_domain_violation=False).unwrapped
        ran, step_fused = [0], env._step_fused
        env._step_fused = lambda action: (ran.__setitem__(0, ran[0] + 1) or step_fused(action)) if fused else None
        rng = np.random.default_rng(8)
        steps, done = [env.reset(seed=8)], False
        while not done:
            steps.append(env.step(rng.uniform(-1.3, 1.3, 3 * env.n)))
            done = steps[-1][2] or steps[-1][3]
        infos = [s[4] for s in steps[1:]]
        assert any(info["projected"].any() for info in infos) and any(info["action_clipped"] for info in infos)
        return pickle.dumps(steps), ran[0]

    (fused, ran), (parts, _) = episode(True), episode(False)
    assert fused == parts and ran >= 10


def test_a_loop_reset_gives_a_fresh_loops_trace_with_a_halted_steps_rows_zero():
    """ClosedLoop keeps its record arrays over resets (the env's decision state holds them): a run
    after a reset gives the trace of a new loop, and a halted Python step's rows are zero, not the
    last run's."""
    from ppc_gym.control.funnel import TwoFunnelPPC
    from ppc_gym.experiment import make_plant
    from ppc_gym.rollout import ClosedLoop
    from ppc_gym.tasks import load_task

    task = load_task("case1")
    plant = make_plant(task, None, 0)
    reference = task.reference(plant.dt)

    def funnel(halt_limit):
        return TwoFunnelPPC(K_q=5.0, K_y=20.0, rho_q=0.2, rho_y=2.0, halt_limit=halt_limit, n=plant.n)

    used = ClosedLoop(plant, funnel(10.0), reference)
    used.reset(seed=0)
    used.run(3000)
    assert used.k == 3000 and np.abs(used.arrays()["tau"]).min() > 0
    used.controller = funnel(1e-3)  # halts within the rows the first run wrote
    used.reset(seed=0)
    used.run(3000)
    fresh = ClosedLoop(make_plant(task, None, 0), funnel(1e-3), reference)
    fresh.reset(seed=0)
    fresh.run(3000)
    assert 1 < used.k < 3000 and used.controller.halted
    a, b = used.arrays(), fresh.arrays()
    assert a.keys() == b.keys() and all(np.array_equal(a[key], b[key]) for key in a)
    assert not a["tau"][-1].any() and not a["saturated"][-1].any() and not a["contact"][-1]


def test_compiled_projection_search_gives_the_numpy_searchs_point():
    """GainSpace._nearest (its arithmetic compiled, numpy's exp and log) returns _nearest_numpy's point,
    bit for bit, over random states, margins and actions, those where nothing is admissible among them."""
    from ppc_gym.envs.gains import GainSpace

    space = GainSpace(7, w2_range=[(0.2 + 0.1 * j, 15.0 + j) for j in range(7)])
    rng = np.random.default_rng(4)
    at_top = 0
    for _ in range(400):
        j, (xa, xw) = int(rng.integers(7)), rng.uniform(-1.0, 1.0, 2)
        alpha_dq, chi = rng.normal(0.0, 10.0 ** rng.uniform(-3, 1.5)), rng.normal(0.0, 10.0 ** rng.uniform(-3, 1))
        margin = rng.uniform(0.3, 0.99)
        compiled = space._nearest(j, xa, xw, alpha_dq, chi, margin)
        assert compiled == space._nearest_numpy(j, xa, xw, alpha_dq, chi, margin)
        at_top += compiled[1] == 1.0
    assert 0 < at_top < 400
