"""ppc_gym: safe trajectory tracking of robot arms with prescribed performance control.

    import gymnasium as gym, ppc_gym
    env = gym.make("BaxterShelfPPC-v0")
"""
import os

# MuJoCo picks its OpenGL backend when first imported; without a display only EGL renders
# (figures, rgb_array frames, the depth camera). An explicit MUJOCO_GL always wins.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"

from ppc_gym.envs.registration import register_envs  # noqa: E402

register_envs()
