"""Gymnasium's conventions for the registered ids: the env checker passes headless with its defaults (the
render modes listed are the ones that work here), the episode length is documented and kept, and every
registered id is listed in docs/envs.md."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import ppc_gym  # noqa: F401  (registers the ids)
from ppc_gym.tasks import task_files

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _python(code: str, **env) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL")}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env={**environ, **env}
    )


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="headless means no DISPLAY on Linux")
def test_gymnasium_env_checker_passes_headless_with_its_defaults():
    """check_env(env.unwrapped) with no argument renders every mode in metadata["render_modes"]: without a
    display that is rgb_array alone (through EGL), and the check passes."""
    code = (
        "import gymnasium as gym, ppc_gym\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "env = gym.make('BaxterFreeSinePPC-v0')\n"
        "check_env(env.unwrapped)\n"
        "print(env.unwrapped.metadata['render_modes'])\n"
    )
    out = _python(code, MUJOCO_GL="egl")
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().splitlines()[-1] == "['rgb_array']"


def test_human_is_listed_where_there_is_a_display_and_refused_clearly_where_not():
    code = (
        "import gymnasium as gym, ppc_gym\n"
        "print(gym.make('BaxterFreeSinePPC-v0').unwrapped.metadata['render_modes'])\n"
        "try:\n"
        "    gym.make('BaxterFreeSinePPC-v0', render_mode='human')\n"
        "except ValueError as exc:\n"
        "    print(exc)\n"
    )
    shown = _python(code, DISPLAY=":99")  # making the env opens no window: only render() would
    assert shown.returncode == 0, shown.stderr[-3000:]
    assert shown.stdout.splitlines()[0] == "['rgb_array', 'human']"
    if sys.platform.startswith("linux"):
        headless = _python(code)
        assert headless.returncode == 0, headless.stderr[-3000:]
        assert headless.stdout.splitlines()[0] == "['rgb_array']"
        assert "render_mode='human' needs a display" in headless.stdout


@pytest.mark.parametrize("decision_interval", [50, 20])
def test_an_episode_ends_truncated_after_max_episode_steps(decision_interval):
    """No TimeLimit is registered (docs/envs.md): the env truncates itself at the end of the reference."""
    kwargs = {"duration_s": 0.5, "terminate_on_bound": False, "terminate_on_domain_violation": False}
    env = gym.make("BaxterFreeSinePPC-v0", decision_interval=decision_interval, **kwargs)
    assert env.spec.max_episode_steps is None
    obs, info = env.reset(seed=0)
    action = env.unwrapped.gains_to_action(**info["gains"])
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
    assert truncated and not terminated
    assert steps == env.unwrapped.max_episode_steps == -(-(env.unwrapped.loop.steps - 1) // decision_interval)
    limited = gym.make("BaxterFreeSinePPC-v0", max_episode_steps=3, **kwargs)  # Gymnasium's TimeLimit
    limited.reset(seed=0)
    assert [limited.step(action)[3] for _ in range(3)] == [False, False, True]


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.parametrize("decision_interval", [50, 20, 7, "episode"])
def test_no_control_period_is_simulated_past_the_last_sample_of_the_reference(decision_interval, fast):
    """Issue 24: a reference of N samples t_0..t_{N-1} is N - 1 control periods. An episode asks for
    ceil((N - 1) / d) decisions (one with decision="episode"), every sample is measured and recorded, and
    the plant stops at t_{N-1}, as with ClosedLoop.run; fast: the compiled loop and accounting, else the
    Python loop and the numpy accounting. The vector env asks for as many decisions."""
    from ppc_gym.envs.vector import PPCVecEnv
    from ppc_gym.rollout import ClosedLoop

    kwargs = {"duration_s": 0.5, "terminate_on_bound": False, "terminate_on_domain_violation": False}
    kwargs.update(
        {"decision": "episode"} if decision_interval == "episode" else {"decision_interval": decision_interval}
    )
    env = gym.make("BaxterFreeSinePPC-v0", **kwargs).unwrapped
    env.fast = fast
    env.loop.compiled = env.loop.compiled and fast
    reference, N = env.reference, env.reference.steps
    elapsed = float(reference.t[-1] - reference.t[0])
    decisions = 1 if decision_interval == "episode" else math.ceil((N - 1) / decision_interval)
    assert N == 501 and env.max_episode_steps == decisions
    assert env.frame_skip == (N - 1 if decision_interval == "episode" else decision_interval) * env.plant.substeps
    obs, info = env.reset(seed=0)
    action = env.gains_to_action(**info["gains"])
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
    assert truncated and not terminated and steps == decisions
    assert env.loop.k == N and info["t"] == reference.t[-1]
    assert env.plant.time == pytest.approx(elapsed, abs=1e-9)  # not t_{N-1} + dt

    loop = ClosedLoop(env.plant, env.law, reference, compiled=fast and env.loop.compiled)
    loop.reset(seed=0)
    loop.run()
    assert loop.k == N and loop.trace().t[-1] == reference.t[-1]
    assert env.plant.time == pytest.approx(elapsed, abs=1e-9)

    vec = PPCVecEnv([lambda: gym.make("BaxterFreeSinePPC-v0", **kwargs)])
    vec.seed(0)
    vec.reset()
    steps, dones = 0, [False]
    while not dones[0] and steps <= decisions:
        _, _, dones, infos = vec.step(action[None])
        steps += 1
    assert steps == decisions and infos[0]["TimeLimit.truncated"] and infos[0]["t"] == reference.t[-1]
    vec.close()


def test_every_registered_id_is_listed_in_docs_envs_md():
    listed = set(re.findall(r"^\| `([A-Za-z]+-v\d+)` \|", (DOCS / "envs.md").read_text(), re.M))
    registered = {env_id for env_id, spec in gym.registry.items() if str(spec.entry_point).startswith("ppc_gym.")}
    assert registered == set(task_files()) and registered <= listed, sorted(registered - listed)
