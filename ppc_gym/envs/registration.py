"""Registration of the env ids defined in envs/ (one YAML file per id)."""
from __future__ import annotations

import gymnasium as gym


def register_envs() -> None:
    """Register every id found in envs/; safe to call more than once."""
    from ppc_gym.tasks import task_files

    for env_id in task_files():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point="ppc_gym.envs.tracking:PPCTrackingEnv", kwargs={"task": env_id})
