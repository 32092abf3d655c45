"""Test-suite setup shared by every module."""
import os

# MuJoCo picks its OpenGL backend when it is first imported: headless rendering (figures, the
# depth camera of the point-cloud path) needs EGL chosen before any test module imports mujoco.
os.environ.setdefault("MUJOCO_GL", "egl")
