"""Registration of the env ids defined in envs/ (one YAML file per id).

A task file (model, joints, reference, bounds) registers an env on that task. A file with
`generic: true` registers the generic env, its `kwargs` being the defaults of gym.make.
"""

from __future__ import annotations

import gymnasium as gym

ENTRY_POINT = "ppc_gym.envs.tracking:PPCTrackingEnv"


def env_kwargs(path) -> dict:
    """The gym.make defaults of the id defined by the file at path (a task file is checked when made)."""
    from ppc_gym.config import read_yaml
    from ppc_gym.tasks import GenericEnvFile

    raw = read_yaml(path)
    if isinstance(raw, dict) and raw.get("generic"):
        return dict(GenericEnvFile.from_dict(raw, str(path)).kwargs)
    return {"task": path.stem}


def register_envs() -> None:
    """Register every id found in envs/; safe to call more than once."""
    from ppc_gym.tasks import task_files

    for env_id, path in task_files().items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs=env_kwargs(path))
