"""The user's path to a shipped RL policy (docs/rl.md, "Running a shipped policy"): load_policy -> make_env ->
predict acts as the comparison's "rl" tuner does, the env records its wrappers in env.spec, and an env the
policy was not trained for is refused, naming the difference."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import ppc_gym  # noqa: E402
from ppc_gym.comparison import evaluate_one  # noqa: E402
from ppc_gym.tasks import load_task  # noqa: E402
from ppc_gym.tuning.rl import ShippedPolicy, ShippedRL, policies_dir  # noqa: E402
from ppc_gym.tuning.rl_schedule import DomainGuard, StartupSchedule  # noqa: E402
from ppc_gym.tuning.tuners import TuningProblem  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
PAYLOAD = 1.5  # a held-out payload of the leaderboard (the policy trained on 0 and 1.8 kg)


@pytest.fixture(scope="module")
def policy():
    return ppc_gym.load_policy("ppo_lag_case1", seed=0)


def _docs_block() -> tuple[str, str]:
    """docs/rl.md's "Running a shipped policy" example and the line it says it prints."""
    text = (DOCS / "rl.md").read_text().split("## Running a shipped policy", 1)[1]
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    printed = re.search(r"prints `([^`]*)`", text).group(1)
    return code, printed


def test_the_docs_three_lines_reproduce_the_comparisons_run_of_the_policy(tmp_path, capsys):
    """docs/rl.md's example (load_policy, make_env, predict over one whole episode) gives exactly the worst
    |e|/w1 that compare-tuners' "rl" tuner (evaluate_one -> policy_run) gets at that payload, no unsafe
    step, and prints what the page says."""
    code, printed = _docs_block()
    assert 'load_policy("ppo_lag_case1", seed=0)' in code and f"make_env(payload_kg={PAYLOAD})" in code
    scope: dict = {}
    exec(compile(code, "docs/rl.md", "exec"), scope)
    assert capsys.readouterr().out.strip() == printed
    info, worst = scope["info"], scope["worst"]
    assert info["t"] == pytest.approx(10.0, abs=0.002) and info["terminated_by"] is None

    problem = TuningProblem(task=load_task("case1"), train_payloads=(0.0, 1.8), budget_sim_s=600.0, seed=0)
    tuned = ShippedRL().tune(problem)
    results = evaluate_one(problem.task, "rl_seed0", tuned, "ideal", PAYLOAD, True, tmp_path)
    assert worst == max(results["max_error_ratio"])  # exactly: the same physics, the same actions
    assert worst < 1.0 and info["episode_cost"] == 0
    held_out = ShippedPolicy("ppo_lag_case1", 0).record["held_out"][f"{PAYLOAD:g}"]
    assert worst == pytest.approx(held_out["worst_error_ratio"], rel=1e-6)  # the row written when shipped


def test_the_env_records_its_wrappers_for_gym_make(policy):
    env = policy.make_env(payload_kg=PAYLOAD)
    names = [w.name for w in env.spec.additional_wrappers]
    assert names == ["DomainGuard", "StartupSchedule"]
    assert env.spec.additional_wrappers[0].kwargs == {"guard_s": 0.8}
    rebuilt = gym.make(env.spec)
    assert isinstance(rebuilt, StartupSchedule) and isinstance(rebuilt.env, DomainGuard)
    policy.check_env(rebuilt)  # accepted: the same env
    a, _ = env.reset(seed=0)
    b, _ = rebuilt.reset(seed=0)
    for _ in range(3):
        action = policy.predict(a)
        a, *_ = env.step(action)
        b, *_ = rebuilt.step(action)
        np.testing.assert_array_equal(a, b)


def test_an_env_the_policy_was_not_trained_for_is_refused_naming_the_difference(policy):
    with pytest.raises(ValueError, match=r"decision_interval 50, trained with 20"):
        policy.make_env(payload_kg=PAYLOAD, decision_interval=50)
    # the env: the record's settings without the wrappers the policy acts through
    kwargs = {**policy.record["env_kwargs"], "payload_choices": None, "payload_kg": PAYLOAD}
    plain = gym.make("BaxterFreeSinePPC-v0", **kwargs)
    with pytest.raises(ValueError, match=r"missing DomainGuard, StartupSchedule; wrappers none, trained with"):
        policy.check_env(plain)
    with pytest.raises(ValueError, match=r"wrappers DomainGuard\(guard_s=0.8\) around StartupSchedule"):
        policy.check_env(DomainGuard(StartupSchedule(plain, 0.8, 0.5, base_gains="ppc_hand_case1"), guard_s=0.8))
    with pytest.raises(ValueError, match=r"StartupSchedule\(schedule_s=0.8, scale=1.0"):
        policy.check_env(StartupSchedule(DomainGuard(plain, guard_s=0.8), 0.8, 1.0, base_gains="ppc_hand_case1"))
    with pytest.raises(ValueError, match=r"env id 'CartPole-v1', trained with 'BaxterFreeSinePPC-v0'.*shape"):
        policy.check_env(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match=r"not trained for this env"):
        policy.run_episode(plain)
    # predict alone: an observation of another shape, or of an env without the StartupSchedule
    obs, _ = plain.reset(seed=0)
    obs, *_ = plain.step(policy.predict(obs))  # at t = 0 the two envs' observations agree
    with pytest.raises(ValueError, match=r"phase t/T = 0.00667.*without that wrapper"):
        policy.predict(obs)
    with pytest.raises(ValueError, match=r"shape \(50,\).*gives \(51,\)"):
        policy.predict(obs[:-1])


def test_an_unknown_policy_lists_the_shipped_ones():
    with pytest.raises(
        FileNotFoundError, match=r"no shipped policy ppo_nope for seed 0; shipped: .*ppo_lag_case1_seed0"
    ):
        ppc_gym.load_policy("ppo_nope")


def _zoo_env(run: Path, env_id: str, **kwargs) -> gym.Env:
    """The env rl_zoo3.enjoy builds from an exported folder: gym.make with args.yml's env_kwargs, then
    config.yml's env_wrapper entries in order (rl_zoo3.utils.get_wrapper_class)."""
    import importlib

    import yaml

    params = run / env_id
    config = yaml.load((params / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    args = yaml.load((params / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert yaml.load((params / "env_kwargs.yml").read_text(), Loader=yaml.UnsafeLoader) == args["env_kwargs"]
    env = gym.make(env_id, **{**args["env_kwargs"], **kwargs})
    for entry in config["env_wrapper"]:
        ((name, settings),) = entry.items()
        module, _, cls = name.rpartition(".")
        env = getattr(importlib.import_module(module), cls)(env, **settings)
    return env


def test_the_export_in_rl_zoo3s_layout_builds_the_policys_env(policy, tmp_path):
    run = policy.export_rl_zoo3(tmp_path)
    assert run == tmp_path / "ppo" / "BaxterFreeSinePPC-v0_1"
    assert (run / "BaxterFreeSinePPC-v0.zip").read_bytes() == (policies_dir() / "ppo_lag_case1_seed0.zip").read_bytes()
    env = _zoo_env(run, "BaxterFreeSinePPC-v0", payload_kg=PAYLOAD)
    policy.check_env(env)  # the same env id, decision interval, gain ranges and wrappers as make_env's
    made = policy.make_env(payload_kg=PAYLOAD)
    assert env.spec.additional_wrappers == made.spec.additional_wrappers
    assert env.spec.kwargs == {k: v for k, v in made.spec.kwargs.items() if k != "record_trace"}


def _installed(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


needs_rl_zoo3 = pytest.mark.skipif(
    not _installed("rl_zoo3"), reason="rl_zoo3 is not installed (pip install -e '.[zoo]')"
)


def _zoo(command: list[str], cwd: Path, timeout: int = 300, **env):
    """Run `python ARGS` (an rl-zoo3 command) in cwd, env's None values removed from the environment; fail with
    its stderr's end if it fails."""
    import os
    import subprocess
    import sys

    environ = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
    out = subprocess.run(
        [sys.executable, *command], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=environ
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out


@needs_rl_zoo3
def test_rl_zoo3_enjoy_runs_the_exported_policy_as_make_env_does(policy, tmp_path):
    """`python -m rl_zoo3.enjoy --gym-packages ppc_gym ... --no-render` on the export: one whole episode of 41
    decisions whose return (printed to 2 decimals) is the one of the episode make_env gives."""
    policy.export_rl_zoo3(tmp_path / "agents")
    env = policy.make_env(payload_kg=PAYLOAD)
    obs, _ = env.reset(seed=0)
    ret, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy.predict(obs))
        ret, steps, done = ret + reward, steps + 1, terminated or truncated
    assert steps == env.get_wrapper_attr("max_episode_steps")  # 41: the 10 s run's phase reaches 0.8 s a decision later
    command = ["-m", "rl_zoo3.enjoy", "--algo", "ppo", "--env", "BaxterFreeSinePPC-v0"]
    command += ["--gym-packages", "ppc_gym", "-f", str(tmp_path / "agents"), "--exp-id", "1", "--no-render"]
    command += ["-n", str(steps), "--device", "cpu", "--env-kwargs", f"payload_kg:{PAYLOAD}"]
    out = _zoo(command, tmp_path)
    assert f"Episode Length {steps}" in out.stdout and steps == 41
    assert f"Episode Reward: {ret:.2f}" in out.stdout and "1 Episodes" in out.stdout


@needs_rl_zoo3
@pytest.mark.skipif(not _installed("moviepy"), reason="moviepy is not installed (pip install -e '.[zoo]')")
def test_rl_zoo3_record_video_films_the_exported_policy_headless(policy, tmp_path):
    """docs/rl.md's record_video line (rl_zoo3.record_video run after `import ppc_gym`, since it has no
    --gym-packages) writes an mp4 of the env's rgb_array frames without a display and without MUJOCO_GL, which
    `import ppc_gym` sets to a headless backend there (as the page's command has it)."""
    import imageio.v2 as imageio

    policy.export_rl_zoo3(tmp_path / "agents")
    command = ["-c", "import ppc_gym, runpy; runpy.run_module('rl_zoo3.record_video', run_name='__main__')"]
    command += ["--algo", "ppo", "--env", "BaxterFreeSinePPC-v0", "-f", str(tmp_path / "agents"), "--exp-id", "1"]
    command += ["-n", "8", "--deterministic", "--env-kwargs", f"payload_kg:{PAYLOAD}", "-o", str(tmp_path / "video")]
    headless = {"DISPLAY": None, "WAYLAND_DISPLAY": None, "MUJOCO_GL": None, "PYOPENGL_PLATFORM": None}
    _zoo(command, tmp_path, **(headless if sys.platform.startswith("linux") else {}))
    (video,) = (tmp_path / "video").glob("*.mp4")
    frames = [frame for frame in imageio.get_reader(str(video), format="ffmpeg")]  # not list(): it asks the len, inf
    assert len(frames) == 9 and frames[0].shape == (480, 640, 3)  # the reset's frame and one per decision
    assert frames[0].std() > 5  # the scene, not a blank frame


@needs_rl_zoo3
def test_rl_zoo3_train_with_the_exported_settings_trains_episodes_of_the_shipped_length(policy, tmp_path):
    """`python -m rl_zoo3.train ... --conf-file EXPORT/train.yml` (the shipped training settings: 3 s
    episodes, the start-up schedule, the Lagrangian penalty) trains on episodes as long as the policy's:
    rl-zoo3's Monitor, under the env_wrapper, counts the plain env's steps, i.e. the schedule's decisions
    (StartupSchedule.max_episode_steps, 40) and the one step that holds the gains to the end, 41 in all,
    and each env's 256-step rollout holds 256 // 40 whole episodes."""
    import yaml

    run = policy.export_rl_zoo3(tmp_path / "agents")
    conf = run / "BaxterFreeSinePPC-v0" / "train.yml"
    block = yaml.safe_load(conf.read_text())["BaxterFreeSinePPC-v0"]
    assert block["env_kwargs"] == policy.record["env_kwargs"] and block["n_steps"] == 256 and block["n_envs"] == 2
    env = gym.make("BaxterFreeSinePPC-v0", **block["env_kwargs"])
    ((name, settings),) = block["env_wrapper"][0].items()
    assert name.endswith(".StartupSchedule") and settings == policy.record["schedule"]
    decisions = StartupSchedule(env, **settings).max_episode_steps
    assert decisions == 40  # 0.8 s of 20 ms decisions, the last one also holding the gains to 3 s
    command = ["-m", "rl_zoo3.train", "--algo", "ppo", "--env", "BaxterFreeSinePPC-v0", "--gym-packages", "ppc_gym"]
    command += ["--conf-file", str(conf), "-n", "200", "-f", str(tmp_path / "logs"), "--seed", "0"]
    command += ["--device", "cpu", "--eval-freq", "-1"]
    _zoo(command, tmp_path)
    monitors = sorted((tmp_path / "logs" / "ppo" / "BaxterFreeSinePPC-v0_1").glob("*.monitor.csv"))
    assert len(monitors) == 2
    for monitor in monitors:
        lengths = [int(line.split(",")[1]) for line in monitor.read_text().splitlines()[2:]]
        assert lengths == [decisions + 1] * (256 // decisions)
