"""Gymnasium's conventions for the registered ids: the env checker passes headless with its defaults (the
render modes listed are the ones that work here), the episode length is documented and kept, and every
registered id is listed in docs/envs.md."""

from __future__ import annotations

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
    assert steps == env.unwrapped.max_episode_steps == -(-env.unwrapped.loop.steps // decision_interval)
    limited = gym.make("BaxterFreeSinePPC-v0", max_episode_steps=3, **kwargs)  # Gymnasium's TimeLimit
    limited.reset(seed=0)
    assert [limited.step(action)[3] for _ in range(3)] == [False, False, True]


def test_every_registered_id_is_listed_in_docs_envs_md():
    listed = set(re.findall(r"^\| `([A-Za-z]+-v\d+)` \|", (DOCS / "envs.md").read_text(), re.M))
    registered = {env_id for env_id, spec in gym.registry.items() if str(spec.entry_point).startswith("ppc_gym.")}
    assert registered == set(task_files()) and registered <= listed, sorted(registered - listed)
