"""Offscreen rendering (env frames, the shelf figures, the depth camera) with an error that says what to set.

MuJoCo picks its OpenGL backend from MUJOCO_GL once, when it is first imported, so ppc_gym cannot pick
one for you at render time, and it no longer sets MUJOCO_GL at import (that changed rendering for
everything else in the process). Without a display, start Python with MUJOCO_GL=egl (or osmesa);
the test command does.
"""

from __future__ import annotations

import os

import mujoco


def offscreen_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """mujoco.Renderer(model, height, width), or a RuntimeError naming the OpenGL backend to set."""
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except (mujoco.FatalError, RuntimeError, ImportError, AttributeError) as exc:
        backend = os.environ.get("MUJOCO_GL")
        display = os.environ.get("DISPLAY")
        raise RuntimeError(
            f"MuJoCo could not create an OpenGL context for offscreen rendering (MUJOCO_GL="
            f"{backend if backend is not None else 'unset'}, DISPLAY={display or 'unset'}): "
            + (
                "without a display, set MUJOCO_GL=egl (or MUJOCO_GL=osmesa) in the environment before Python "
                "starts, e.g. `MUJOCO_GL=egl python ...`; MuJoCo reads it when first imported"
                if not display
                else f"check that the display {display} accepts OpenGL, or set MUJOCO_GL=egl"
            )
            + f" ({type(exc).__name__}: {exc})"
        ) from exc
