"""Test session set-up. MuJoCo reads MUJOCO_GL once, when first imported, and `import ppc_gym` does not set
it: without a display the tests render through EGL, as the README's test command (`MUJOCO_GL=egl pytest`)
asks. An explicit MUJOCO_GL wins."""

import os

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
