"""ppc_gym: safe trajectory tracking of robot arms with prescribed performance control.

import gymnasium as gym, ppc_gym
env = gym.make("BaxterShelfPPC-v0")
"""

from importlib.metadata import PackageNotFoundError, version

try:  # the one place the version is written is pyproject.toml; the installed metadata carries it
    __version__ = version("ppc_gym")
except PackageNotFoundError:  # a source tree on sys.path without an installed distribution
    __version__ = "0+unknown"

# Rendering without a display needs MUJOCO_GL=egl (or osmesa) set before Python starts: importing
# ppc_gym does not set it (see ppc_gym.plant.render).
from ppc_gym.envs.registration import register_envs  # noqa: E402

register_envs()
