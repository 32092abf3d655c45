"""The Gymnasium layer: registration, both env checkers, determinism, the action policy, the
projection, payload, rendering, vectorisation, the generic arm, and equality with experiment.run."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ppc_gym  # noqa: F401  (registers the ids)
from ppc_gym.envs.gains import GainSpace, chi_at
from ppc_gym.tasks import task_files

ARM = Path(__file__).parent / "assets" / "three_link_arm.xml"
T = np.linspace(0.0, 2.0, 41)
ARM_REFERENCE = {
    "t": T,
    "q_d": np.stack([0.4 * np.sin(np.pi * T / 2), -0.5 * np.sin(np.pi * T / 2), 0.3 * np.sin(np.pi * T)], axis=1),
}
ARM_KWARGS = {"model_xml": str(ARM), "reference": ARM_REFERENCE, "w1": 0.05}
ARM_GAINS = {"a": 2.0, "c": 20.0, "w2": 6.0}  # gains with which the test arm tracks inside its bounds
SHORT = {"duration_s": 0.2}  # 5 decisions of 50 steps: the checkers stay fast


def make_kwargs(env_id: str) -> dict:
    return {**SHORT, **(ARM_KWARGS if env_id == "PPCTracking-v0" else {})}


IDS = sorted(task_files())


def test_every_envs_file_is_registered_and_the_headline_ids_exist():
    assert {"BaxterFreeSinePPC-v0", "PPCTracking-v0"} <= set(IDS)
    for env_id in IDS:
        assert env_id in gym.registry
        assert gym.registry[env_id].entry_point == "ppc_gym.envs.tracking:PPCTrackingEnv"


def test_module_prefixed_id_works_without_importing_the_package():
    code = (
        "import gymnasium as gym; env = gym.make('ppc_gym:BaxterFreeSinePPC-v0', duration_s=0.2); "
        "obs, _ = env.reset(seed=0); print(obs.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/", timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(51,)"


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker(env_id):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, **make_kwargs(env_id))
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", IDS)
def test_stable_baselines3_env_checker(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, **make_kwargs(env_id))
    sb3_checker.check_env(env.unwrapped, warn=True)


def test_generic_env_without_a_model_is_a_clear_error():
    with pytest.raises(ValueError, match="model_xml"):
        gym.make("PPCTracking-v0")
    with pytest.raises(ValueError, match="shape"):
        gym.make("PPCTracking-v0", model_xml=str(ARM), reference={"t": T, "q_d": np.zeros((T.size, 7))}, w1=0.05)
    with pytest.raises(ValueError, match="not actuated hinge"):
        gym.make("PPCTracking-v0", **ARM_KWARGS, joints=["shoulder", "knee"])


def run_episode(env, action, seed=0, options=None):
    obs, info = env.reset(seed=seed, options=options)
    observations, infos, rewards = [obs], [info], []
    while True:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        infos.append(info)
        rewards.append(reward)
        if terminated or truncated:
            return np.array(observations), rewards, infos, terminated


def test_reset_with_a_seed_is_bit_identical():
    # Case 1 leaves the law's domain at start-up with most gains: keep running through it here
    kwargs = {**SHORT, "payload_range": (0.0, 2.0), "terminate_on_domain_violation": False}
    runs = []
    for _ in range(2):
        env = gym.make("BaxterFreeSinePPC-v0", **kwargs)
        env.action_space.seed(5)
        actions = [env.action_space.sample() * 0.1 for _ in range(4)]
        obs, info = env.reset(seed=11)
        seq, payload = [obs], info["payload_kg"]
        for a in actions:
            obs, *_ = env.step(a)
            seq.append(obs)
        runs.append((np.array(seq), payload))
    assert runs[0][1] == runs[1][1] and 0.0 <= runs[0][1] <= 2.0
    assert np.array_equal(runs[0][0], runs[1][0])
    env = gym.make("BaxterFreeSinePPC-v0", **kwargs)
    assert env.reset(seed=12)[1]["payload_kg"] != runs[0][1]  # the payload does come from the seed


def test_non_finite_actions_are_an_error_and_leave_the_env_usable():
    env = gym.make("PPCTracking-v0", **ARM_KWARGS)
    env.reset(seed=0)
    good = env.unwrapped.gains_to_action(**ARM_GAINS)
    for bad_value in (np.nan, np.inf, -np.inf):
        bad = good.copy()
        bad[4] = bad_value
        with pytest.raises(ValueError, match=r"entries \[4\]"):
            env.step(bad)
    assert env.unwrapped.loop.k == 0  # nothing ran
    with pytest.raises(ValueError, match="shape"):
        env.step(good[:-1])
    obs, *_, info = env.step(good)
    assert np.all(np.isfinite(obs)) and not info["action_clipped"]


def test_out_of_range_actions_are_clipped():
    env = gym.make("PPCTracking-v0", **ARM_KWARGS)
    env.reset(seed=0)
    big = np.full(env.action_space.shape, 7.0)
    big[:3] = -1e30
    obs, reward, *_, info = env.step(big)
    space = env.unwrapped.gain_space
    assert info["action_clipped"]
    assert np.allclose(info["gains"]["a"], space.ranges["a"][:, 0])
    assert np.allclose(info["gains"]["c"], space.ranges["c"][:, 1])
    assert np.all(np.isfinite(obs)) and np.isfinite(reward) and env.observation_space.contains(obs)


def test_action_maps_to_gains_on_log_scales_and_back():
    space = GainSpace(2, a_range=(1.0, 100.0), c_range=[(2.0, 8.0), (1.0, 4.0)], w2_range=(0.5, 20.0))
    gains = space.to_gains(np.array([-1.0, 1.0, 0.0, 0.0, 0.0, 1.0]))
    assert np.allclose(gains["a"], [1.0, 100.0]) and np.allclose(gains["c"], [4.0, 2.0])
    x = np.random.default_rng(0).uniform(-1, 1, 6)
    assert np.allclose(space.to_action(space.to_gains(x)), x, atol=1e-12)
    with pytest.raises(ValueError, match="a_range"):
        GainSpace(2, a_range=(5.0, 1.0))


def test_projection_is_admissible_and_nearest():
    space = GainSpace(1)
    rng = np.random.default_rng(1)
    fine = np.linspace(-1, 1, 801)
    for _ in range(30):
        alpha_dq, chi, x = rng.normal(0, 2, 1), rng.normal(0, 0.3, 1), rng.uniform(-1, 1, 3)
        y, changed = space.project(x, alpha_dq, chi, margin=0.9)
        g = space.to_gains(y)
        lam2 = abs(alpha_dq[0] + g["a"][0] * chi[0])
        need = lam2 / 0.9
        if need <= space.ranges["w2"][0, 1]:  # some action in range is admissible
            assert lam2 < g["w2"][0]
            # no admissible point of a fine grid is closer than the projection (up to grid spacing)
            xa, xw = np.meshgrid(fine, fine)
            a, w2 = space.value("a", xa.ravel()), space.value("w2", xw.ravel())
            ok = np.abs(alpha_dq[0] + a * chi[0]) <= 0.9 * w2
            d = np.hypot(xa.ravel() - x[0], xw.ravel() - x[2])[ok].min()
            assert np.hypot(y[0] - x[0], y[2] - x[2]) <= d + 1e-3
        assert changed[0] == (not np.allclose(y, x))
        assert y[1] == x[1]  # c never enters the domain


def test_env_projects_an_action_that_would_leave_the_domain():
    env = gym.make("PPCTracking-v0", **ARM_KWARGS, initial_gains=ARM_GAINS)
    env.reset(seed=0)
    u = env.unwrapped
    for _ in range(6):  # into the run, where alpha = 1 and chi, dq are not zero
        env.step(u.gains_to_action(**ARM_GAINS))
    q, dq = u._state()
    k = u.loop.k
    greedy = u.gains_to_action(a=100.0, c=20.0, w2=0.5)  # largest a, smallest w2
    law = u.law
    lam1, lam2 = law.transformed_errors(u.reference.t[k], q, dq, u.reference.q[k])
    assert np.any(np.abs(lam2 + (100.0 - law.a) * chi_at(lam1, u.w1)) >= 0.5)  # unprojected: out of domain
    _, _, _, _, info = env.step(greedy)
    assert info["projected"].any()
    new = {g: np.array(v) for g, v in info["gains"].items()}
    chi = chi_at(lam1, u.w1)
    assert np.all(np.abs(u.law.alpha(u.reference.t[k]) * dq + new["a"] * chi) < new["w2"])


def test_constant_paper_gains_reproduce_experiment_run_bit_for_bit():
    from ppc_gym.experiment import run
    from ppc_gym.tasks import load_task
    from ppc_gym.control.gain_sets import GainSet

    env = gym.make("BaxterFreeSinePPC-v0", decision="episode", record_trace=True, terminate_on_domain_violation=False)
    u = env.unwrapped
    paper = u.initial_gains  # the task's gain set (ppc_paper_case1)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(u.gains_to_action(**paper))
    assert truncated and not terminated and u.loop.k == u.reference.steps
    for g in ("a", "c", "w2"):
        np.testing.assert_allclose(info["gains"][g], paper[g], rtol=1e-12)
    used = GainSet(name="env", controller="ppc", values={**info["gains"], "t_u": u.t_u})
    results, trace = run(load_task("BaxterFreeSinePPC-v0"), used, seed=0)
    assert info["rmste"] == pytest.approx(results["rmste"], rel=1e-12)
    np.testing.assert_array_equal(info["max_error_ratio"], results["max_error_ratio"])
    np.testing.assert_array_equal(info["saturation_fraction"], results["saturation_fraction"])
    mine, theirs = u.trace().arrays(), trace.arrays()
    for key in (
        "t",
        "q",
        "qd",
        "dq",
        "dqd",
        "e",
        "tau",
        "tau_cmd",
        "saturated",
        "domain_violation",
        "contact",
        "lambda1",
        "lambda2",
    ):
        np.testing.assert_array_equal(mine[key], theirs[key], err_msg=key)


def test_generic_arm_tracks_inside_its_bounds_with_constant_gains():
    env = gym.make("PPCTracking-v0", **ARM_KWARGS, initial_gains=ARM_GAINS)
    obs, rewards, infos, terminated = run_episode(env, env.unwrapped.gains_to_action(**ARM_GAINS))
    last = infos[-1]
    assert not terminated and last["terminated_by"] is None
    assert max(last["max_error_ratio"]) < 1.0 and all(i["cost"] == 0.0 for i in infos)
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
    assert len(rewards) == int(np.ceil((env.unwrapped.reference.steps - 1) / 50))  # N - 1 control periods
    assert last["min_clearance_m"] > 0.2  # the arm never nears the wall


def test_contact_terminates_with_a_cost_and_the_penalty():
    swing = {"t": T, "q_d": np.stack([1.5 * np.sin(np.pi * T / 4), 0 * T, 0 * T], axis=1)}
    env = gym.make("PPCTracking-v0", model_xml=str(ARM), reference=swing, w1=0.1, initial_gains=ARM_GAINS)
    _, rewards, infos, terminated = run_episode(env, env.unwrapped.gains_to_action(**ARM_GAINS))
    assert terminated and infos[-1]["terminated_by"] == "contact" and infos[-1]["cost_contact"] == 1.0
    assert rewards[-1] < -env.unwrapped.violation_penalty + 1.0
    assert infos[-1]["min_clearance_m"] < 0.01


def test_broken_bound_terminates():
    weak = {"a": 1.0, "c": 1.0, "w2": 20.0}  # too weak to hold a 5 mrad bound
    env = gym.make(
        "PPCTracking-v0", **{**ARM_KWARGS, "w1": 0.005}, terminate_on_domain_violation=False, initial_gains=weak
    )
    _, _, infos, terminated = run_episode(env, env.unwrapped.gains_to_action(**weak))
    info = infos[-1]
    assert terminated and info["terminated_by"] == "bound" and info["cost_bound"] == 1.0
    assert info["t"] >= env.unwrapped.t_u and max(info["max_error_ratio"]) >= 1.0
    env = gym.make("PPCTracking-v0", **{**ARM_KWARGS, "w1": 0.005}, initial_gains=weak)
    assert run_episode(env, env.unwrapped.gains_to_action(**weak))[2][-1]["terminated_by"] in ("domain", "bound")


def test_episode_decision_is_one_step():
    env = gym.make("PPCTracking-v0", **ARM_KWARGS, decision="episode")
    _, rewards, infos, _ = run_episode(env, env.unwrapped.gains_to_action(**ARM_GAINS))
    step_env = gym.make("PPCTracking-v0", **ARM_KWARGS)
    _, step_rewards, _, _ = run_episode(step_env, step_env.unwrapped.gains_to_action(**ARM_GAINS))
    assert len(rewards) == 1 and infos[-1]["t"] == pytest.approx(T[-1])
    assert rewards[0] == pytest.approx(sum(step_rewards), rel=1e-9)  # the return does not depend on the mode


def test_payload_from_options_or_range_sets_mass_and_inertia():
    import mujoco

    env = gym.make("BaxterFreeSinePPC-v0", **SHORT, payload_range=(0.5, 1.0))
    model = env.unwrapped.plant.model
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "payload")
    _, info = env.reset(seed=0, options={"payload": 1.8})
    assert info["payload_kg"] == 1.8 and model.body_mass[body] == pytest.approx(1.8)
    assert model.body_inertia[body] == pytest.approx(np.full(3, 0.4 * 1.8 * 0.04**2))
    sampled = [env.reset(seed=s)[1]["payload_kg"] for s in range(5)]
    assert all(0.5 <= p <= 1.0 for p in sampled) and len(set(sampled)) == 5
    with pytest.raises(ValueError, match="payload"):
        env.reset(options={"payload": 3.0})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"mass": 1.0})


def test_payload_choices_draw_only_the_given_payloads_each_as_likely():
    env = gym.make("BaxterFreeSinePPC-v0", **SHORT, payload_choices=[0.0, 1.8])
    drawn = [env.reset(seed=s)[1]["payload_kg"] for s in range(40)]
    assert set(drawn) == {0.0, 1.8} and 10 <= drawn.count(1.8) <= 30  # nothing between them
    assert drawn == [env.reset(seed=s)[1]["payload_kg"] for s in range(40)]  # the seed decides
    with pytest.raises(ValueError, match="payload_kg and payload_choices"):
        gym.make("BaxterFreeSinePPC-v0", **SHORT, payload_kg=1.0, payload_choices=[0.0])


def test_render_fps_follows_the_decision_interval():
    assert gym.make("PPCTracking-v0", **ARM_KWARGS).metadata["render_fps"] == 20
    assert gym.make("PPCTracking-v0", **ARM_KWARGS, decision_interval=10).metadata["render_fps"] == 100


def test_rgb_array_rendering_headless():
    code = (
        "import gymnasium as gym, ppc_gym, numpy as np; "
        f"env = gym.make('PPCTracking-v0', model_xml={str(ARM)!r}, reference={{'t': [0, 1], "
        "'q_d': [[0, 0, 0], [0.2, 0, 0]]}, w1=0.05, render_mode='rgb_array', width=64, height=48); "
        "env.reset(seed=0); img = env.render(); print(img.shape, img.dtype, int(img.std() > 0)); env.close()"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    if out.returncode != 0 and ("EGL" in out.stderr or "gl" in out.stderr.lower()):
        pytest.skip(f"no headless GL here: {out.stderr.strip().splitlines()[-1]}")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["(48,", "64,", "3)", "uint8", "1"]


def test_make_vec():
    envs = gym.make_vec("BaxterFreeSinePPC-v0", num_envs=2, vectorization_mode="sync", duration_s=0.2)
    obs, _ = envs.reset(seed=[1, 2])
    assert obs.shape == (2, 51)
    obs, reward, terminated, truncated, info = envs.step(np.zeros((2, 21), dtype=np.float32))
    assert obs.shape == (2, 51) and reward.shape == (2,) and np.all(np.isfinite(obs))
    envs.close()


def test_stable_baselines3_subproc_vec_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import SubprocVecEnv

    vec = SubprocVecEnv([_arm_env_factory for _ in range(2)], start_method="spawn")
    try:
        obs = vec.reset()
        assert obs.shape == (2, 23)
        for _ in range(3):
            obs, reward, done, infos = vec.step(np.zeros((2, 9), dtype=np.float32))
        assert np.all(np.isfinite(obs)) and "cost" in infos[0]
    finally:
        vec.close()


def _arm_env_factory():
    import ppc_gym  # noqa: F401, F811  (the child process registers the ids)

    return gym.make("PPCTracking-v0", **ARM_KWARGS, duration_s=0.5)


def test_generic_env_plans_and_searches_its_bounds_from_its_own_scene(tmp_path, monkeypatch):
    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path))
    start, goal = [0.3, 0.3, 0.2], [-0.8, -0.5, -0.3]
    reference = {
        "start": start,
        "goal": goal,
        "planner": {"algorithm": "rrtconnect", "time_limit_s": 5.0},
        "bounds": {"samples": 300, "configurations": 1, "certify_points": 10, "certify_samples": 10},
    }
    env = gym.make(
        "PPCTracking-v0", model_xml=str(ARM), reference=reference, speed_limit=2.0, terminate_on_domain_violation=False
    )
    u = env.unwrapped
    np.testing.assert_allclose(u.reference.q[0], start, atol=1e-9)
    np.testing.assert_allclose(u.reference.q[-1], goal, atol=1e-6)
    assert np.all(u.w1 > 0) and u.task.planning_report()["bounds"]["certificate"]["certified"]
    _, _, infos, terminated = run_episode(env, np.zeros(9))
    assert not terminated and infos[-1]["t"] == pytest.approx(u.reference.duration)
    assert infos[-1]["min_clearance_m"] > 0
    with pytest.raises(Exception, match="goal is in collision: link .* obstacle 'wall'"):
        gym.make(
            "PPCTracking-v0", model_xml=str(ARM), reference={**reference, "goal": [1.2, 0.4, 0.2]}, speed_limit=2.0
        )


def _cost_from_trace(env) -> dict:
    """Unsafe physics steps per cause, recomputed from the episode's trace alone."""
    core = env.unwrapped
    trace = core.trace()
    judged = trace.t >= core.t_u
    bound = judged & np.any(np.abs(trace.e) >= core.w1, axis=1)
    domain = trace.domain_violation.any(axis=1) & ~bound
    return {"bound": int(bound.sum()), "domain": int(domain.sum()), "contact": int(trace.contact.sum())}


@pytest.mark.parametrize("terminate", [False, True])
def test_cost_counts_every_unsafe_physics_step_with_termination_on_and_off(terminate):
    """Case 1 with the paper's gains and 1.8 kg leaves the law's domain in the start-up: every such physics
    step is cost, per cause, whether or not the episode ends there; the totals match the trace."""
    env = gym.make(
        "BaxterFreeSinePPC-v0",
        duration_s=1.0,
        payload_kg=1.8,
        record_trace=True,
        terminate_on_domain_violation=terminate,
        terminate_on_bound=terminate,
    )
    action = env.unwrapped.gains_to_action(**{g: env.unwrapped.initial_gains[g] for g in ("a", "c", "w2")})
    _, _, infos, terminated = run_episode(env, action)
    expected = _cost_from_trace(env)
    assert expected["domain"] > 0  # the case is one that has something to count
    for part in ("bound", "domain", "contact"):
        assert sum(i[f"cost_{part}"] for i in infos) == expected[part], part
    assert all(i["cost"] == sum(i[f"cost_{p}"] for p in ("bound", "domain", "contact", "halt")) for i in infos)
    last = infos[-1]
    assert last["episode_cost"] == sum(i["cost"] for i in infos)
    assert last["episode_cost_parts"]["domain"] == expected["domain"]
    assert terminated == terminate  # off: the run goes on to its end, cost and all
    if not terminate:
        assert env.unwrapped.loop.k == env.unwrapped.reference.steps
