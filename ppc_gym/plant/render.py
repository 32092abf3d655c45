"""Offscreen rendering (env frames, the shelf figures, the depth camera) with an error that says what to set.

MuJoCo picks its OpenGL backend from MUJOCO_GL once, when it is first imported. Without a display, `import
ppc_gym` sets MUJOCO_GL=egl (else osmesa) where it is unset and mujoco not yet imported
(ppc_gym/_headless_gl.py), so frames render headless as they do in Gymnasium's MuJoCo envs. Where no backend
can render (mujoco imported first with GLFW and no display, an EGL without a driver, ...), `offscreen_renderer`
raises a RuntimeError naming what to set, and raises it again at every later call without retrying: MuJoCo's
GLFW context comes out empty without a display, and mjr_makeContext called without a context fails inside a
static initialisation of libmujoco, after which any later call in the process aborts it (libc++abi: "recursive
initialization"). So where MuJoCo's backend is GLFW, glfw.init is tried first and its failure ends there, and
after any failure MuJoCo is not asked again.
"""

from __future__ import annotations

import os
import warnings

import mujoco

from ppc_gym import _headless_gl

_NAMES = {"egl": "EGL", "osmesa": "OSMesa"}
_failure: str | None = None  # the first failure's message; no context is tried again in this process


def offscreen_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """mujoco.Renderer(model, height, width), or a RuntimeError naming the OpenGL backend to set."""
    global _failure
    if _failure is not None:
        raise RuntimeError(_failure + " (it failed before in this process, and is not tried again)")
    glfw_error = _glfw_cannot_open()
    if glfw_error is not None:
        _failure = _message(f"GLFW cannot open: {glfw_error}")
        raise RuntimeError(_failure)
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except ValueError:  # an image larger than the model's offscreen buffer: no context was tried
        raise
    except Exception as exc:  # FatalError, RuntimeError, ImportError, PyOpenGL's errors: the backend's
        _failure = _message(f"{type(exc).__name__}: {exc}")
        raise RuntimeError(_failure) from exc


def _glfw_cannot_open() -> str | None:
    """Why MuJoCo's GLFW context would come out empty (glfw.init fails: no display), or None where MuJoCo's
    backend is not GLFW or GLFW initialises."""
    context = getattr(mujoco, "GLContext", None)
    if not str(getattr(context, "__module__", "")).startswith("mujoco.glfw"):
        return None
    try:
        import glfw

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ok = glfw.init()  # what mujoco.glfw.GLContext calls first; True again once initialised
    except Exception as exc:  # glfw.ERROR_REPORTING = "raise", or no GLFW library
        return f"{type(exc).__name__}: {exc}"
    if ok:
        return None
    return "; ".join(str(w.message) for w in caught) or "glfw.init() failed"


def _message(cause: str) -> str:
    backend = os.environ.get("MUJOCO_GL")
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    where = f"MUJOCO_GL={backend if backend is not None else 'unset'}"
    if _headless_gl.chosen is not None and backend == _headless_gl.chosen:
        where += ", set by ppc_gym since there is no display"
    where += f", DISPLAY={os.environ.get('DISPLAY') or 'unset'}"
    if display:
        advice = f"check that the display {display} accepts OpenGL, or set MUJOCO_GL=egl"
    elif backend is None and _headless_gl.not_chosen == "mujoco imported first":
        advice = (
            "mujoco was imported before ppc_gym with MUJOCO_GL unset, so it took GLFW, which needs a display: "
            "import ppc_gym before mujoco (it then picks EGL or OSMesa), or start Python with MUJOCO_GL=egl "
            "(or MUJOCO_GL=osmesa), e.g. `MUJOCO_GL=egl python ...`; MuJoCo reads it when first imported"
        )
    elif backend is None and _headless_gl.not_chosen is not None:
        advice = (
            f"there is no display, and ppc_gym could not pick a headless backend ({_headless_gl.not_chosen}): "
            "install EGL or OSMesa (e.g. Debian's libegl1 or libosmesa6), or start Python with a MUJOCO_GL that "
            "works here, e.g. `MUJOCO_GL=egl python ...`; MuJoCo reads it when first imported"
        )
    elif backend in ("egl", "osmesa"):
        other = "osmesa" if backend == "egl" else "egl"
        advice = (
            f"check that {_NAMES[backend]} works on this machine (its driver or library), or start Python with "
            f"MUJOCO_GL={other}; MuJoCo reads it when first imported"
        )
    else:
        advice = (
            "without a display, set MUJOCO_GL=egl (or MUJOCO_GL=osmesa) in the environment before Python "
            "starts, e.g. `MUJOCO_GL=egl python ...`; MuJoCo reads it when first imported"
        )
    return f"MuJoCo could not create an OpenGL context for offscreen rendering ({where}): {advice} ({cause})"
