"""N copies of a PPC env as one Stable-Baselines3 VecEnv whose physics run on worker threads.

`PPCVecEnv` is SB3's `DummyVecEnv` (same reset, auto-reset, `terminal_observation`,
`TimeLimit.truncated`, get_attr/set_attr/env_method) with one change in `step_wait`: each env's step
is split in three (`PPCTrackingEnv._begin_step`, `_run`, `_end_step`) and the middle part, the
decision's physics steps in the compiled closed loop (which releases the GIL around mj_step), runs
for all N envs on `workers` threads. Each env keeps its own MjModel/MjData, RNG and episode, so the
results are those of N single envs stepped one after the other (tests/test_vector_env.py).

    from ppc_gym.envs.vector import make_ppc_vec_env
    venv = make_ppc_vec_env("BaxterFreeSinePPC-v0", n_envs=8, workers=2, seed=0)

`python -m ppc_gym.bench` measures it against DummyVecEnv and SubprocVecEnv.
"""

from __future__ import annotations

import numbers
from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv
from stable_baselines3.common.vec_env import SubprocVecEnv as _SB3SubprocVecEnv

from ppc_gym.envs.tracking import PPCTrackingEnv


class PPCVecEnv(DummyVecEnv):
    """DummyVecEnv over PPC envs (`env_fns`: callables returning them, gym.make-wrapped or not)
    whose decisions' physics run on `workers` threads (1: in this thread, one env after another)."""

    def __init__(self, env_fns, workers: int | None = 1):
        workers = 1 if workers is None else workers  # None: the default, one thread
        whole = isinstance(workers, numbers.Real) and not isinstance(workers, bool) and float(workers).is_integer()
        if not whole or workers < 1:
            raise ValueError(f"workers must be a whole number >= 1, got {workers!r} (None stands for 1)")
        super().__init__(env_fns)
        self._ppc = [env.unwrapped for env in self.envs]
        bad = sorted({type(env).__name__ for env in self._ppc if not isinstance(env, PPCTrackingEnv)})
        if bad:
            self.close()
            raise ValueError(
                f"PPCVecEnv takes PPC envs (PPCTrackingEnv, e.g. gym.make('BaxterFreeSinePPC-v0')), got {bad}"
            )
        self.workers = min(int(workers), self.num_envs)
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 1 else None

    def step_async(self, actions) -> None:
        """actions: one per env, shape (num_envs, action size); any other shape is a ValueError naming it."""
        expected = (self.num_envs, *self.action_space.shape)
        try:
            shape = np.shape(actions)
        except ValueError:  # ragged rows
            shape = "ragged"
        if shape != expected:
            raise ValueError(f"actions must have shape {expected} (one action per env), got shape {shape}")
        super().step_async(actions)

    def step_wait(self):
        envs = self._ppc
        decisions = [env._begin_step(action) for env, action in zip(envs, self.actions)]
        outcomes = self._physics(decisions)
        for i, env in enumerate(envs):
            obs, self.buf_rews[i], terminated, truncated, self.buf_infos[i] = env._end_step(decisions[i], *outcomes[i])
            self.buf_dones[i] = terminated or truncated
            self.buf_infos[i]["TimeLimit.truncated"] = truncated and not terminated  # as DummyVecEnv
            if self.buf_dones[i]:
                self.buf_infos[i]["terminal_observation"] = obs
                obs, self.reset_infos[i] = self.envs[i].reset()
            self._save_obs(i, obs)
        # each info is a new dict every step, so a list copy stands for DummyVecEnv's deepcopy
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), list(self.buf_infos)

    def _physics(self, decisions) -> list[tuple]:
        """(cause, counts) of every env's decision, its physics run on the worker threads."""
        envs = self._ppc
        if self._pool is None:
            return [env._run(decision[2]) for env, decision in zip(envs, decisions)]

        def share(w: int) -> list[tuple[int, tuple]]:
            return [(i, envs[i]._run(decisions[i][2])) for i in range(w, len(envs), self.workers)]

        done = dict(pair for part in self._pool.map(share, range(self.workers)) for pair in part)
        return [done[i] for i in range(len(envs))]

    def close(self) -> None:
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown()
            self._pool = None
        super().close()


def make_ppc_vec_env(
    env_id: str, n_envs: int, *, workers: int | None = 1, seed: int | None = None, env_kwargs: dict | None = None
) -> PPCVecEnv:
    """n_envs copies of gym.make(env_id, **env_kwargs) in a PPCVecEnv, seeded seed, seed + 1, ...
    as SB3's make_vec_env seeds them (workers None: the default, 1).

    Parameters
    ----------
    env_id : str
        A registered id whose env is a PPCTrackingEnv (BaxterFreeSinePPC-v0, PPCTracking-v0, ...); any other
        env is a ValueError naming its class.
    n_envs : int
        The number of envs, a whole number >= 1 (a bool is a ValueError).
    workers : int or None
        Threads that run the envs' physics, a whole number >= 1, at most n_envs of them used; 1 or None
        (the default): in this thread, one env after another.
    seed : int, optional
        Env i is reset with seed + i at the first reset (SB3's `VecEnv.seed`; the action spaces are not
        seeded). Default None: not seeded.
    env_kwargs : dict, optional
        Keyword arguments of every env's gym.make (PPCTrackingEnv's Parameters, or gym.make's own such as
        max_episode_steps), the same for all; default none.

    Returns
    -------
    PPCVecEnv
        An SB3 VecEnv of n_envs envs, not yet reset, whose steps give what the envs stepped one after
        another give (auto-reset, `terminal_observation`, `TimeLimit.truncated` as DummyVecEnv's).
    """
    if not isinstance(n_envs, (int, float, np.integer, np.floating)) or isinstance(n_envs, bool):
        raise ValueError(f"n_envs must be a whole number >= 1, got {n_envs!r}")
    if not np.isfinite(n_envs) or int(n_envs) != n_envs or n_envs < 1:
        raise ValueError(f"n_envs must be a whole number >= 1, got {n_envs!r}")
    kwargs = dict(env_kwargs or {})
    venv = PPCVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(int(n_envs))], workers=workers)
    if seed is not None:
        venv.seed(seed)
    return venv


# ----- env workers in processes: an env's error reaches the trainer ---------------------------------
_WORKER_ERROR = "ppc_gym_worker_error"  # info key of an error caught in an env worker


class _ErrorsToParent(gym.Wrapper):
    """In an env worker: an exception of step or reset is caught and sent up in the info dict (as
    type name and message: not every exception pickles), so that the worker lives and answers."""

    def __init__(self, env):
        super().__init__(env)
        self._last_obs = np.zeros(env.observation_space.shape, env.observation_space.dtype)

    def _caught(self, exc: Exception) -> dict:
        return {_WORKER_ERROR: (type(exc).__name__, isinstance(exc, ValueError), str(exc))}

    def reset(self, **kwargs):
        try:
            obs, info = self.env.reset(**kwargs)
        except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
            return self._last_obs, self._caught(exc)
        self._last_obs = obs
        return obs, info

    def step(self, action):
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        except Exception as exc:  # noqa: BLE001 - sent to the parent, which raises it
            return self._last_obs, 0.0, True, False, self._caught(exc)
        self._last_obs = obs
        return obs, reward, terminated, truncated, info


class _Forwarding:
    """env_fn, its env wrapped in _ErrorsToParent (a class, not a closure: it pickles for any start method)."""

    def __init__(self, env_fn):
        self.env_fn = env_fn

    def __call__(self):
        return _ErrorsToParent(self.env_fn())


class SubprocVecEnv(_SB3SubprocVecEnv):
    """SB3's SubprocVecEnv, except that an exception in an env worker is raised here, naming the env.

    SB3's worker lets an env's exception end the worker process, and its parent waits for the
    answer: forever when another worker (forked while the pipes were open) holds the dead one's end
    of the pipe, else it gets a bare EOFError (and close() then waits on the dead worker). Here the
    worker answers with the error and this process raises it: a ValueError stays a ValueError."""

    def __init__(self, env_fns, start_method: str | None = None):
        super().__init__([_Forwarding(fn) for fn in env_fns], start_method)

    def step_wait(self):
        obs, rewards, dones, infos = super().step_wait()
        _raise_forwarded(infos)
        _raise_forwarded(self.reset_infos)  # the reset after a step that ended an episode
        return obs, rewards, dones, infos

    def reset(self):
        obs = super().reset()
        _raise_forwarded(self.reset_infos)
        return obs


def _raise_forwarded(infos) -> None:
    """The first error an env worker sent up, raised here (a ValueError as a ValueError)."""
    for i, info in enumerate(infos):
        if info and _WORKER_ERROR in info:
            name, value_error, message = info[_WORKER_ERROR]
            if value_error:
                raise ValueError(f"env {i}: {message}")
            raise RuntimeError(f"env {i}: {name} in its worker process: {message}")
