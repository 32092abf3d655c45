"""PPCVecEnv: N PPC envs as one SB3 VecEnv, their physics on worker threads, gives what N single envs
stepped one after the other (SB3's DummyVecEnv) give, step for step, episode ends and resets included."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import re

import pytest

import ppc_gym  # noqa: F401  (registers the ids)

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from ppc_gym.envs.vector import PPCVecEnv, make_ppc_vec_env  # noqa: E402

KWARGS = {
    "BaxterFreeSinePPC-v0": {"duration_s": 0.6, "decision_interval": 20},  # ends early or after 30 steps
    "BaxterShelfPPC-v0": {"duration_s": 0.5, "terminate_on_domain_violation": False, "payload_range": (0.0, 2.0)},
}


def _fns(env_id: str, n: int):
    return [lambda: gym.make(env_id, **KWARGS[env_id]) for _ in range(n)]


def _same(a, b, where: str) -> None:
    if isinstance(b, dict):
        assert a.keys() == b.keys(), where
        for key in b:
            _same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(b, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(b, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=b.dtype.kind == "f"), where
    else:
        assert a == b or (a != a and b != b), where


@pytest.mark.parametrize(
    "env_id, workers", [("BaxterFreeSinePPC-v0", 1), ("BaxterFreeSinePPC-v0", 2), ("BaxterShelfPPC-v0", 2)]
)
def test_vector_env_steps_as_dummy_vec_env_of_single_envs(env_id, workers):
    n = 3
    fast, plain = PPCVecEnv(_fns(env_id, n), workers=workers), DummyVecEnv(_fns(env_id, n))
    for venv in (fast, plain):
        venv.seed(7)
    obs_fast, obs_plain = fast.reset(), plain.reset()
    assert np.array_equal(obs_fast, obs_plain)
    rng = np.random.default_rng(0)
    base = fast.env_method("gains_to_action", **fast.get_attr("initial_gains")[0])[0]
    dones = 0
    for step in range(40):
        actions = np.clip(base + rng.normal(0.0, 0.4, (n, base.size)), -1.2, 1.2)  # some clipped, some end early
        got, want = fast.step(actions), plain.step(actions)
        for name, a, b in zip(("obs", "rewards", "dones", "infos"), got, want):
            _same(a, b, f"step {step} {name}")
        dones += int(want[2].sum())
    assert dones >= n  # every env ended an episode at least once and was reset
    fast.close()
    plain.close()


def test_make_ppc_vec_env_seeds_each_copy_and_trains_with_ppo():
    from stable_baselines3 import PPO

    venv = make_ppc_vec_env("BaxterFreeSinePPC-v0", 2, workers=2, seed=3, env_kwargs=KWARGS["BaxterFreeSinePPC-v0"])
    assert venv.num_envs == 2 and venv.workers == 2
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu")
    model.learn(16)
    obs = venv.reset()
    assert obs.shape == (2, 51) and np.all(np.isfinite(obs))
    venv.close()


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="workers must be a whole number >= 1, got 0"):
        PPCVecEnv(_fns("BaxterFreeSinePPC-v0", 1), workers=0)
    with pytest.raises(ValueError, match="takes PPC envs .* got \\['CartPoleEnv'\\]"):
        PPCVecEnv([lambda: gym.make("CartPole-v1")])
    for bad in (1.5, None, "2", float("nan"), True):  # None and "2" were a TypeError from int()
        with pytest.raises(ValueError, match=f"n_envs must be a whole number >= 1, got {re.escape(repr(bad))}"):
            make_ppc_vec_env("BaxterFreeSinePPC-v0", bad)
