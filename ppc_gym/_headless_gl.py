"""MuJoCo's OpenGL backend on a machine without a display, chosen before MuJoCo is first imported.

MuJoCo reads MUJOCO_GL once, when `mujoco` is first imported (its gl_context module); unset means GLFW, which
needs a display. `import ppc_gym` imports no MuJoCo, so ppc_gym/__init__.py calls `choose()` before anything
else can: on Linux with neither DISPLAY nor WAYLAND_DISPLAY set, MUJOCO_GL unset and `mujoco` not yet
imported, it sets MUJOCO_GL=egl, else osmesa, whichever library loads (PYOPENGL_PLATFORM, where set to one of
them, names it). This is the one case where MuJoCo's default cannot render at all, so nothing that worked
changes; Gymnasium's own MuJoCo envs likewise fall back from GLFW to EGL and OSMesa. A MUJOCO_GL the user set
always wins, and where there is a display nothing is set. Where `mujoco` was imported before ppc_gym, the
backend is already fixed: rendering then fails with an error that says so (ppc_gym.plant.render), never at
import.
"""

from __future__ import annotations

import ctypes
import os
import sys

# The shared libraries PyOpenGL loads for each headless platform (OpenGL/platform/ctypesloader.py)
_LIBRARIES = {"egl": ("libEGL.so.1", "libEGL.so"), "osmesa": ("libOSMesa.so", "libOSMesa.so.8", "libOSMesa.so.6")}

# What `choose()` found when ppc_gym was imported (read by plant.render for its error message)
chosen: str | None = None  # the MUJOCO_GL that ppc_gym set, or None
not_chosen: str | None = None  # on a headless machine with MUJOCO_GL unset, why none was set: see `choose()`


def headless() -> bool:
    """A Linux machine with neither DISPLAY nor WAYLAND_DISPLAY: GLFW (MuJoCo's default) cannot open there."""
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _loads(backend: str) -> bool:
    for name in _LIBRARIES[backend]:
        try:
            ctypes.CDLL(name)
        except OSError:
            continue
        return True
    return False


def choose() -> str | None:
    """Set MUJOCO_GL to a headless backend where MuJoCo's default cannot render (see the module's docstring).

    Returns
    -------
    str or None
        The value set ("egl" or "osmesa"), or None where nothing was set: MUJOCO_GL given, a display, not
        Linux, `mujoco` already imported, PYOPENGL_PLATFORM set to another platform, or no library loads
        (the last three recorded in `not_chosen`).
    """
    global chosen, not_chosen
    if "MUJOCO_GL" in os.environ or not headless():
        return None
    if "mujoco" in sys.modules:
        not_chosen = "mujoco imported first"
        return None
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform and platform not in _LIBRARIES:
        not_chosen = f"PYOPENGL_PLATFORM={platform}"
        return None
    for backend in [platform] if platform else list(_LIBRARIES):
        if _loads(backend):
            os.environ["MUJOCO_GL"] = chosen = backend
            return backend
    library = {"egl": "libEGL", "osmesa": "libOSMesa"}.get(platform)
    not_chosen = (
        f"PYOPENGL_PLATFORM={platform}, and no {library} loads" if library else "neither libEGL nor libOSMesa loads"
    )
    return None
