"""Rendering without a display (issue 26, item 4): `import ppc_gym` picks a headless OpenGL backend where MuJoCo's
default cannot render (ppc_gym/_headless_gl.py), so Gymnasium's checker passes with its defaults and no
MUJOCO_GL; where no backend can render, only render() fails, with an error that says what to set, and never
aborts the process (ppc_gym/plant/render.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

from ppc_gym.plant import render

ASSETS = Path(__file__).parent / "assets"
HEADLESS_ONLY = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="headless means no DISPLAY on Linux")
# Every registered ppc_gym id, with what it needs to be made at all (the generic env takes a model and a reference)
NEEDS = {"PPCTracking-v0": {"model_xml": str(ASSETS / "geared_two_link.xml"), "reference": "sine", "w1": 0.1}}


def _python(code: str, **env) -> subprocess.CompletedProcess:
    """code in a fresh interpreter with no display and none of MuJoCo's or PyOpenGL's settings, plus env."""
    unset = ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")
    environ = {k: v for k, v in os.environ.items() if k not in unset}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env={**environ, **env}
    )


@HEADLESS_ONLY
def test_gymnasium_env_checker_passes_headless_with_its_defaults_on_every_registered_id():
    """check_env(env.unwrapped) with no argument renders every mode in metadata["render_modes"] (rgb_array
    alone without a display), with MUJOCO_GL and DISPLAY unset: exit 0, every id checked."""
    code = f"""
import os, warnings
import numpy as np
import gymnasium as gym, ppc_gym
from gymnasium.utils.env_checker import check_env
warnings.simplefilter("ignore")
needs = {NEEDS!r}
ids = sorted(i for i, s in gym.registry.items() if str(s.entry_point).startswith("ppc_gym."))
print("MUJOCO_GL", os.environ.get("MUJOCO_GL"))
for env_id in ids:
    kwargs = dict(needs.get(env_id, {{}}))
    if kwargs.get("reference") == "sine":
        t = np.linspace(0.0, 1.0, 11)
        kwargs["reference"] = {{"t": t, "q_d": np.stack([0.3 + 0.2 * np.sin(t), -0.4 + 0.1 * t], axis=1)}}
    env = gym.make(env_id, **kwargs)
    check_env(env.unwrapped)
    frame = env.unwrapped.spec.make(render_mode="rgb_array")
    frame.reset(seed=0)
    image = frame.render()
    assert image.ndim == 3 and image.dtype == np.uint8 and image.max() > image.min(), env_id
    print("checked", env_id, env.unwrapped.metadata["render_modes"])
"""
    out = _python(code)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert lines[0] in ("MUJOCO_GL egl", "MUJOCO_GL osmesa")  # set by ppc_gym: the only value that works here
    checked = [line.split()[1] for line in lines[1:]]
    assert "BaxterShelfPPC-v0" in checked and "PPCTracking-v0" in checked and len(checked) >= 6
    assert all(line.endswith("['rgb_array']") for line in lines[1:])


@HEADLESS_ONLY
@pytest.mark.parametrize("mujoco_gl", ["glfw", None])
def test_render_without_a_working_backend_raises_clearly_and_the_process_goes_on(mujoco_gl):
    """mujoco imported before ppc_gym, with MUJOCO_GL=glfw or unset (GLFW) and no display: ppc_gym cannot pick
    a backend. Making, resetting and stepping work; render() raises a RuntimeError saying what to set, again
    for a second env of another id, and the process ends normally (it was aborted by libc++abi before: a
    second mjr_makeContext after the first failed)."""
    code = """
import mujoco
import gymnasium as gym, ppc_gym
for env_id in ("BaxterFreeSinePPC-v0", "BaxterShelfPPC-v0"):
    env = gym.make(env_id, render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    env.step(env.unwrapped.gains_to_action(**info["gains"]))
    for _ in range(2):
        try:
            env.render()
        except RuntimeError as exc:
            print("ERROR", exc)
        else:
            print("RENDERED")
    env.close()
print("ALIVE")
"""
    out = _python(code, **({"MUJOCO_GL": mujoco_gl} if mujoco_gl else {}))
    assert out.returncode == 0, (out.returncode, out.stderr[-3000:])
    lines = out.stdout.splitlines()
    assert lines[-1] == "ALIVE" and len(lines) == 5 and all(line.startswith("ERROR") for line in lines[:4])
    assert "libc++abi" not in out.stderr
    first = lines[0]
    assert "could not create an OpenGL context" in first and "MUJOCO_GL=egl" in first and "DISPLAY=unset" in first
    if mujoco_gl:
        assert "MUJOCO_GL=glfw" in first
    else:
        assert "MUJOCO_GL=unset" in first and "mujoco was imported before ppc_gym" in first
    assert all("not tried again" in line for line in lines[1:4])


@pytest.mark.parametrize(
    "given, first, expected",
    [
        ({}, "", "egl|osmesa"),  # headless, unset: ppc_gym picks one
        ({"MUJOCO_GL": "osmesa"}, "", "osmesa"),  # the user's MUJOCO_GL wins
        ({"DISPLAY": ":99"}, "", "None"),  # a display: MuJoCo's default (GLFW) can work, nothing is set
        ({"WAYLAND_DISPLAY": "wayland-0"}, "", "None"),
        ({}, "import mujoco; ", "None"),  # too late: mujoco has read MUJOCO_GL already
    ],
)
def test_import_sets_mujoco_gl_only_where_mujocos_default_cannot_render(given, first, expected):
    if not sys.platform.startswith("linux") and not given:
        pytest.skip("headless means no DISPLAY on Linux")
    code = first + "import os, ppc_gym; print(os.environ.get('MUJOCO_GL'), os.environ.get('PYOPENGL_PLATFORM'))"
    out = _python(code, **given)
    assert out.returncode == 0, out.stderr[-3000:]
    backend, platform = out.stdout.split()
    assert backend in expected.split("|")
    assert platform == "None"  # import ppc_gym imports no MuJoCo (mujoco.egl would set PYOPENGL_PLATFORM)


def test_a_failed_context_is_not_tried_again(monkeypatch):
    """After mjr_makeContext failed once, a second call aborts the process (libmujoco's static initialisation):
    offscreen_renderer raises the first error again without calling MuJoCo."""
    calls = []

    def failing(*args, **kwargs):
        calls.append(args)
        raise mujoco.FatalError("an OpenGL platform library has not been loaded into this process")

    monkeypatch.setattr(render, "_failure", None)
    monkeypatch.setattr(render, "_glfw_cannot_open", lambda: None)
    monkeypatch.setattr(mujoco, "Renderer", failing)
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    with pytest.raises(RuntimeError, match="could not create an OpenGL context") as first:
        render.offscreen_renderer(model, 64, 64)
    assert isinstance(first.value.__cause__, mujoco.FatalError)
    for _ in range(2):
        with pytest.raises(RuntimeError, match="not tried again"):
            render.offscreen_renderer(model, 64, 64)
    assert len(calls) == 1
