"""The RL tuner: a short PPO run trains, saves, and writes evaluation runs in the one result format."""
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from ppc_gym.results import read_run, recompute  # noqa: E402
from ppc_gym.tuning.rl import episode_log, evaluate, load_rl_config, train  # noqa: E402


def test_short_ppo_run_trains_and_evaluates(tmp_path):
    config = load_rl_config("ppo_shelf")
    config.update(total_timesteps=256, n_envs=1, ppo={**config["ppo"], "n_steps": 128, "batch_size": 64})
    config["env_kwargs"] = {**config["env_kwargs"], "duration_s": 2.0}
    model = train(config, tmp_path, progress=False)
    assert (tmp_path / "model.zip").exists() and (tmp_path / "learning_curve.png").exists()
    returns, lengths = episode_log(tmp_path / "monitor")
    assert returns.size == lengths.size >= 1 and np.all(np.isfinite(returns)) and np.all(returns <= 0)
    assert lengths.sum() <= 256  # the finished episodes hold at most the run's 256 decisions
    results = evaluate(model, config, 1.8, tmp_path / "eval")
    saved, arrays = read_run(tmp_path / "eval")
    assert saved["controller"] == "rl_ppo" and saved["payload_kg"] == 1.8
    assert saved["params"]["policy"]["algorithm"] == "PPO"
    fresh = recompute(tmp_path / "eval")
    assert all(saved[k] == v for k, v in fresh.items())
    # with domain violations as a cost (the settings), a 2 s shelf episode runs to its end
    assert results["terminated_by"] is None and results["completed"] and results["duration_s"] == pytest.approx(2.0)


def test_missing_rl_setting_is_named(tmp_path):
    path = tmp_path / "rl.yaml"
    path.write_text("env_id: BaxterShelfPPC-v0\nn_envs: 1\n")
    with pytest.raises(ValueError, match="total_timesteps"):
        load_rl_config(path)
