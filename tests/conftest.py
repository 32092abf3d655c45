"""Test session set-up. MuJoCo reads MUJOCO_GL once, when first imported. `import ppc_gym` sets MUJOCO_GL=egl
(else osmesa) without a display, but only before mujoco is imported, and a test module may import mujoco
first: so without a display the session renders through EGL, as the README's test command
(`MUJOCO_GL=egl pytest`) asks. An explicit MUJOCO_GL wins; tests/test_render_headless.py runs fresh
interpreters without it."""

import os
import signal

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

# A shell without job control starts a background job (`pytest &`, a CI script's child) with SIGINT ignored,
# and processes inherit that: the tests that press Ctrl-C on a `ppc-gym` process would then see it run on.
# A handler (unlike SIG_IGN) is reset to the default at exec, so the CLI processes get Ctrl-C as a user's do.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
