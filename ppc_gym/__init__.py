"""ppc_gym: safe trajectory tracking of robot arms with prescribed performance control.

import gymnasium as gym, ppc_gym
env = gym.make("BaxterShelfPPC-v0")

A shipped RL policy acting as on the leaderboard (docs/rl.md, "Running a shipped policy"):
policy = ppc_gym.load_policy("ppo_lag_case1", seed=0)
env = policy.make_env(payload_kg=1.5)
action = policy.predict(obs)
"""

# First, before anything slow is imported: a Ctrl-C or SIGTERM while `ppc-gym` starts ends it in one line
# (only in the CLI's own process; see ppc_gym/_startup.py).
from ppc_gym import _startup  # noqa: F401

from ppc_gym._version import __version__  # noqa: F401  (pyproject.toml's, from the installed metadata)

# Before anything imports MuJoCo, which reads MUJOCO_GL once: on a Linux machine without a display, and only
# where MUJOCO_GL is unset and mujoco not yet imported, MUJOCO_GL=egl (else osmesa, whichever loads), so that
# rgb_array renders headless as Gymnasium's MuJoCo envs do; a MUJOCO_GL the user set always wins, and with a
# display nothing is set (ppc_gym/_headless_gl.py).
from ppc_gym import _headless_gl  # noqa: E402

_headless_gl.choose()

from ppc_gym.envs.registration import register_envs  # noqa: E402

register_envs()


def load_policy(name: str = "ppo_lag_case1", seed: int = 0):
    """A shipped RL policy, as the leaderboard ran it. Needs the [rl] extra (stable-baselines3).

    Parameters
    ----------
    name : str
        The settings it was trained with (tuning/rl/policies/NAME_seedK.zip): ppo_lag_case1,
        ppo_lag_shelf_delay.
    seed : int
        Its training seed.

    Returns
    -------
    ShippedPolicy
        `.make_env(payload_kg=...)` gives the env it acts on (its wrappers included), `.predict(obs)` its
        action.
    """
    from ppc_gym.tuning.rl import load_policy as _load

    return _load(name, seed)
