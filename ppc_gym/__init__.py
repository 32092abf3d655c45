"""ppc_gym: safe trajectory tracking of robot arms with prescribed performance control.

    import gymnasium as gym, ppc_gym
    env = gym.make("BaxterShelfPPC-v0")
"""
__version__ = "0.1.0"

from ppc_gym.envs.registration import register_envs  # noqa: E402

register_envs()
