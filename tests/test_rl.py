"""The RL tuner: the Lagrange multiplier, the start-up schedule, the held-out split, a short training run
that writes what it promises, and the shipped policies."""

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import ppc_gym  # noqa: E402, F401
from ppc_gym.comparison import HELD_OUT_PAYLOADS  # noqa: E402
from ppc_gym.results import read_run, recompute  # noqa: E402
from ppc_gym.tasks import load_task  # noqa: E402
from ppc_gym.control.gain_sets import load_gain_set  # noqa: E402
from ppc_gym.tuning.lagrangian import LagrangeMultiplier, VecCostPenalty  # noqa: E402
from ppc_gym.tuning.rl import (  # noqa: E402
    ShippedPolicy,
    ShippedRL,
    check_held_out,
    episode_log,
    evaluate,
    evaluation_env,
    load_rl_config,
    make_vec_env,
    policies_dir,
    run_episode,
    train,
)
from ppc_gym.tuning.rl_schedule import DomainGuard, ScheduledPolicy, StartupSchedule, schedule_settings  # noqa: E402
from ppc_gym.tuning.tuners import Hand, TuningProblem  # noqa: E402

CASE1 = "BaxterFreeSinePPC-v0"


# ----- the multiplier -----------------------------------------------------------------------------------
def test_multiplier_rises_when_cost_exceeds_budget_and_falls_when_under():
    lam = LagrangeMultiplier(budget=5.0, lr=0.1, value=1.0)
    assert lam.update([15.0, 25.0]) == pytest.approx(1.0 + 0.1 * (20.0 - 5.0))  # over budget: up
    assert lam.update([0.0, 2.0]) == pytest.approx(2.5 - 0.1 * 4.0)  # under budget: down
    for _ in range(50):
        lam.update([0.0])
    assert lam.value == 0.0  # never negative
    assert lam.history[:2] == pytest.approx([2.5, 2.1])
    with pytest.raises(ValueError, match="at least one episode"):
        lam.update([])
    with pytest.raises(ValueError, match="budget"):
        LagrangeMultiplier(budget=-1.0)


def _penalised_steps(lagrangian: bool, steps: int = 5):
    """A cost-making Case 1 run (the paper's gains leave the law's domain in the start-up) through VecCostPenalty."""

    def make():
        return gym.make(
            CASE1, decision_interval=100, duration_s=0.3, terminate_on_domain_violation=False, terminate_on_bound=False
        )

    envs = VecCostPenalty(
        DummyVecEnv([make]), budget=1.0, lr=0.01, initial=2.0, update_episodes=1, lagrangian=lagrangian
    )
    envs.reset()
    paper = load_gain_set("ppc_paper_case1").values
    action = envs.venv.envs[0].unwrapped.gains_to_action(paper["a"], paper["c"], paper["w2"])[None]
    rewards, costs, dones = [], [], []
    for _ in range(steps):
        _, reward, done, infos = envs.step(action)
        rewards.append(float(reward[0]))
        costs.append(infos[0]["cost"])
        dones.append(bool(done[0]))
    return envs, np.array(rewards), np.array(costs), dones.index(True) + 1


def test_cost_penalty_wrapper_applies_and_updates_lambda_from_episode_costs():
    plain, raw, costs, first = _penalised_steps(lagrangian=False)
    assert plain.multiplier.value == 0.0 and costs.sum() > 0  # the start-up leaves the domain: there is a cost
    lag, penalised, same_costs, _ = _penalised_steps(lagrangian=True)
    np.testing.assert_array_equal(costs, same_costs)
    # the first episode ran with lambda = 2: reward' = (r - 2 cost / 100) / (1 + 2)
    np.testing.assert_allclose(penalised[:first], (raw[:first] - 2.0 * costs[:first] / 100.0) / 3.0, rtol=1e-5)
    first_episode_cost = costs[:first].sum()
    assert lag.multiplier.history[0] == pytest.approx(2.0 + 0.01 * (first_episode_cost - 1.0))  # cost > budget: up
    assert lag.episodes == plain.episodes == 1 and lag.unsafe_episodes == 1
    assert lag.bound_episodes == 0  # 0.3 s at 0 kg: the start-up leaves the domain but holds the bounds
    # one 0.3 s episode and the decisions of the next, 0.1 s each
    assert lag.sim_s == pytest.approx(0.3 + 0.1 * (5 - first), abs=0.002)


# ----- the start-up schedule ----------------------------------------------------------------------------
class ZeroModel:
    """A stand-in for a trained SB3 model: no correction to the base gains."""

    def predict(self, obs, deterministic=True):
        return np.zeros(21), None


def test_schedule_with_zero_correction_holds_the_base_gains_as_the_plain_env_policy_does():
    """Zero corrections = the base gains throughout. The wrapper runs the held tail as one episode-mode
    step; ScheduledPolicy on the plain env (as compare-tuners runs it) holds decision by decision, where
    the env's projection may touch the held gains: the two agree to within a small fraction."""
    kwargs = dict(
        payload_kg=1.8,
        decision_interval=20,
        duration_s=2.0,
        terminate_on_domain_violation=False,
        terminate_on_bound=False,
    )
    schedule = dict(schedule_s=0.8, worst_ratio_weight=0.0, base_gains="ppc_hand_case1")  # as in ppo_lag_case1
    wrapped = StartupSchedule(gym.make(CASE1, **kwargs), **schedule)
    obs, _ = wrapped.reset(seed=0)
    assert obs[7 * 7] == 0.0  # the phase is hidden from the policy
    ret, cost, decisions, done = 0.0, 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = wrapped.step(ZeroModel().predict(obs)[0])
        ret, cost, decisions, done = ret + reward, cost + info["cost"], decisions + 1, terminated or truncated
    assert decisions == 40  # 0.8 s of 20 ms decisions, the last one carrying the held tail
    assert cost == info["episode_cost"] > 0
    hand = load_gain_set("ppc_hand_case1").values
    np.testing.assert_allclose(wrapped.unwrapped.law.c, hand["c"], rtol=1e-5)  # the base gains, held

    plain = gym.make(CASE1, **kwargs)
    policy = ScheduledPolicy(ZeroModel(), schedule_settings(plain, **schedule))
    obs, _ = plain.reset(seed=0)
    plain_ret, plain_cost, done = 0.0, 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = plain.step(policy(obs))
        plain_ret, plain_cost, done = plain_ret + reward, plain_cost + info["cost"], terminated or truncated
    assert ret == pytest.approx(plain_ret, rel=1e-3)
    assert abs(cost - plain_cost) <= 0.02 * plain_cost  # after the start-up the projection rarely acts


# ----- the domain guard -----------------------------------------------------------------------------------
def _hand_run(env, payload: float):
    """Decisions, return and cost parts of the hand-tuned Case 1 set held through one episode."""
    hand = load_gain_set("ppc_hand_case1").values
    action = env.unwrapped.gain_space.to_action({g: hand[g] for g in ("a", "c", "w2")})
    env.reset(seed=0, options={"payload": payload})
    decisions, ret, done = 0, 0.0, False
    while not done:
        _, reward, terminated, truncated, info = env.step(action)
        decisions, ret, done = decisions + 1, ret + reward, terminated or truncated
    return decisions, ret, info["episode_cost_parts"]


def _case1(decision_interval: int):
    return gym.make(
        CASE1,
        decision_interval=decision_interval,
        duration_s=0.8,
        payload_range=(0.0, 2.2),
        terminate_on_domain_violation=False,
        terminate_on_bound=False,
    )


def test_domain_guard_keeps_the_hand_set_inside_the_domain_through_the_start_up():
    """Projected at decisions only (20 ms), the hand-tuned set leaves the law's domain in the start-up
    at 2.2 kg; projected at every control step (the guard) it never does, with gains in their ranges."""
    _, _, plain = _hand_run(_case1(20), 2.2)
    decisions, _, guarded = _hand_run(DomainGuard(_case1(20), guard_s=0.8), 2.2)
    assert plain["domain"] > 50
    assert guarded == {"bound": 0, "domain": 0, "contact": 0, "halt": 0}
    assert decisions == 40  # still one agent decision per 20 ms (801 samples: 800 control periods)


def test_guarded_decision_is_its_control_steps_with_the_decision_reward_scale():
    """A guarded decision runs the same physics as stepping the env one control step at a time with the same
    action: the same costs, and the decision's reward is the mean of its control steps' rewards (the
    scale of an unguarded decision)."""
    decisions, ret, parts = _hand_run(DomainGuard(_case1(20), guard_s=0.8), 1.8)
    steps, step_ret, step_parts = _hand_run(_case1(1), 1.8)
    assert steps == 800 and decisions == 40 and step_parts == parts  # 801 samples: 800 control periods
    assert ret == pytest.approx(step_ret / 20, rel=1e-9)
    with pytest.raises(ValueError, match="guard_s"):
        DomainGuard(_case1(20), guard_s=0.0)


def test_hand_guard_tuner_runs_the_hand_set_inside_the_domain_in_the_comparison():
    """compare-tuners' "hand-guard" row: the hand set through the guard (Tuned.wrap_env in policy_run) keeps
    every step of a 2.2 kg run inside the domain and tracks as the hand set does."""
    from ppc_gym.comparison import policy_run
    from ppc_gym.experiment import run
    from ppc_gym.plant.sim import PlantOptions
    from ppc_gym.tuning.tuners import make_tuner

    task = load_task("case1")
    tuned = make_tuner("hand-guard").tune(TuningProblem(task=task, train_payloads=(0.0, 1.8), budget_sim_s=600.0))
    guarded, _ = policy_run(task, tuned, 2.2, PlantOptions(), 0, "hand-guard_seed0")
    plain, _ = run(task, load_gain_set("ppc_hand_case1"), payload_kg=2.2)
    assert not any(guarded["domain_violation"]) and any(plain["domain_violation"])
    assert max(guarded["max_error_ratio"]) == pytest.approx(max(plain["max_error_ratio"]), abs=0.01)
    assert tuned.sim_s == 240.0 and tuned.evaluations == 24  # the hand set's cost


# ----- held-out split ------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["ppo_lag_case1", "ppo_case1", "sac_lag_case1"])
def test_case1_settings_evaluate_on_held_out_payloads_only(name):
    config = load_rl_config(name)
    assert config["env_kwargs"]["payload_choices"] == [0.0, 1.8] and config["eval_payloads"]  # the tuners' payloads
    assert all(p > 1.8 for p in config["eval_payloads"])  # never a training payload
    assert not set(config["eval_payloads"]) & set(HELD_OUT_PAYLOADS)  # nor the comparison's test payloads
    assert len(config["seeds"]) == 3


def test_evaluation_payload_inside_the_training_range_is_refused():
    config = load_rl_config("ppo_lag_case1")
    config["eval_payloads"] = [2.0, 1.2]
    with pytest.raises(ValueError, match=r"eval_payloads .*0-1.8 kg.*\[1.2\]"):
        check_held_out(config)


def test_settings_errors_name_the_key(tmp_path):
    path = tmp_path / "rl.yaml"
    path.write_text("BaxterShelfPPC-v0:\n  n_envs: 1\n")
    with pytest.raises(ValueError, match="n_timesteps"):
        load_rl_config(path)
    path.write_text("BaxterShelfPPC-v0:\n  n_envs: 1\n  n_timesteps: 10\nppc_gym:\n  algo: dqn\n")
    with pytest.raises(ValueError, match="rl.yaml: key 'ppc_gym.algo': expected 'ppo' or 'sac', given 'dqn'"):
        load_rl_config(path)


def test_model_selection_setting_is_checked_and_plant_options_come_from_the_file(tmp_path):
    from ppc_gym.plant.sim import PlantOptions
    from ppc_gym.tuning.rl import env_kwargs_from_file, env_kwargs_to_file

    assert load_rl_config("ppo_lag_case1")["select_on"] == "train"  # fair to the constant tuners
    config = load_rl_config("ppo_lag_shelf_delay")
    assert config["env_kwargs"]["plant_options"] == PlantOptions(command_delay=True)
    assert env_kwargs_from_file(env_kwargs_to_file(config["env_kwargs"])) == config["env_kwargs"]
    path = tmp_path / "rl.yaml"
    path.write_text("BaxterShelfPPC-v0:\n  n_envs: 1\n  n_timesteps: 10\nppc_gym:\n  select_on: test\n")
    with pytest.raises(ValueError, match="select_on"):
        load_rl_config(path)
    path.write_text(
        "BaxterShelfPPC-v0:\n  n_envs: 1\n  n_timesteps: 10\n  env_kwargs:\n    plant_options: {delay: true}\n"
    )
    with pytest.raises(ValueError, match="plant_options must name PlantOptions fields"):
        load_rl_config(path)


def test_shipped_policies_are_found_by_task_and_tuning_plant():
    from ppc_gym.plant.sim import PlantOptions
    from ppc_gym.tuning.rl import shipped_name

    assert shipped_name("case1", None) == shipped_name("case1", PlantOptions()) == "ppo_lag_case1"
    assert shipped_name("case2", PlantOptions(command_delay=True)) == "ppo_lag_shelf_delay"
    assert shipped_name("case2", None) is None and shipped_name("case1", PlantOptions(q_noise_std=1e-3)) is None
    problem = TuningProblem(
        task=load_task("case1"),
        train_payloads=(0.0, 1.8),
        budget_sim_s=600.0,
        plant_options=PlantOptions(command_delay=True),
    )
    with pytest.raises(ValueError, match="no RL policy is shipped for task case1 tuned on the delay plant"):
        ShippedRL().tune(problem)
    shelf = TuningProblem(
        task=load_task("case2"),
        train_payloads=(0.0, 1.8),
        budget_sim_s=600.0,
        plant_options=PlantOptions(command_delay=True),
        seed=1,
    )
    with pytest.raises(ValueError, match=r"shipped for seeds \[0\], not seed 1; run the comparison with --seeds 0"):
        ShippedRL().tune(shelf)


def _short_config(**extra):
    config = load_rl_config("ppo_lag_case1")
    config.update(
        total_timesteps=128,
        n_envs=1,
        eval_freq=64,
        eval_payloads=[2.1],
        progress_payloads=[1.8],
        hyperparams={**config["hyperparams"], "n_steps": 64, "batch_size": 32, "n_epochs": 2},
        **extra,
    )
    config["env_kwargs"] = {**config["env_kwargs"], "duration_s": 1.0}
    return config


def test_seeds_summary_gives_the_picking_and_the_held_out_scores_apart(tmp_path):
    """summary.json: the kept models' worst |e|/w1 on the payloads that picked them (training ones) and,
    apart, on the held-out ones; the old summary gave the picking score alone as if held out."""
    from ppc_gym.tuning.rl import train_seeds

    summary = train_seeds(_short_config(seeds=[0, 1]), tmp_path, progress=False)
    records = [json.loads((tmp_path / f"seed{k}" / "training.json").read_text()) for k in (0, 1)]
    assert summary["picked_on"] == "train"
    for key in ("worst_error_ratio", "heldout_worst_error_ratio"):
        values = [r["best"][key] for r in records]
        assert summary[key] == values and summary[f"{key}_spread"]["median"] == pytest.approx(np.median(values))
    assert summary["worst_error_ratio"] != summary["heldout_worst_error_ratio"]
    assert json.loads((tmp_path / "summary.json").read_text()) == summary


# ----- a short training run --------------------------------------------------------------------------------
def test_short_ppo_lagrangian_run_trains_evaluates_and_writes_its_record(tmp_path):
    config = _short_config()
    model = train(config, tmp_path, progress=False)
    for name in ("model.zip", "best_model.zip", "learning_curve.png", "training.json"):
        assert (tmp_path / name).exists(), name
    assert any((tmp_path / "tensorboard").rglob("events.out.tfevents*"))
    record = json.loads((tmp_path / "training.json").read_text())
    returns, lengths = episode_log(tmp_path / "monitor")
    assert record["episodes"] == returns.size >= 1 and record["timesteps"] == 128
    assert 0 <= record["bound_episodes"] <= record["unsafe_episodes"] <= record["episodes"]
    assert len(record["episode_costs"]) == record["episodes"]
    assert record["unsafe_episodes"] == sum(c > 0 for c in record["episode_costs"])
    assert record["bound_episodes"] == sum(b > 0 for b in record["episode_bound_steps"])
    assert all(0 <= b <= c for b, c in zip(record["episode_bound_steps"], record["episode_costs"]))
    assert record["sim_s"] == pytest.approx(record["episodes"] * 1.0, abs=1.0)  # whole 1 s episodes, plus a part
    assert [row["timesteps"] for row in record["curve"]] == [64, 128]
    assert all(row["heldout_worst_error_ratio"] > 0 for row in record["curve"])
    # the best model is chosen on the training payloads (select_on: train), safe checkpoints first
    row = min(record["curve"], key=lambda r: (r["train_episode_cost"] > 0, r["train_worst_error_ratio"]))
    assert record["best"] == {
        "unsafe": row["train_episode_cost"] > 0,
        "worst_error_ratio": row["train_worst_error_ratio"],
        "heldout_worst_error_ratio": row["heldout_worst_error_ratio"],  # the same model on payloads it never ran
    }
    results = evaluate(model, config, 2.2, tmp_path / "eval")
    saved, _ = read_run(tmp_path / "eval")
    assert saved["payload_kg"] == 2.2 and saved["params"]["policy"]["algorithm"] == "PPO"
    assert all(saved[k] == v for k, v in recompute(tmp_path / "eval").items())
    assert results["completed"] and results["duration_s"] == pytest.approx(10.0)  # judged on the whole run


def test_unsafe_training_episodes_are_counted_by_each_rule():
    from ppc_gym.tuning.rl_report import unsafe_counts

    counts = unsafe_counts([0, 5, 12, 150, 400], [0, 3, 0, 0, 0], budget=10)
    assert counts["episodes"] == 5 and counts["any_step"] == 4
    assert counts["over_budget_or_bound"] == 4  # 5 steps but a broken bound, 12, 150, 400
    assert counts["bound"] == 1 and counts["over_100"] == 2 and counts["over_300"] == 1
    assert counts["mean_cost"] == pytest.approx(113.4)


# ----- shipped policies --------------------------------------------------------------------------------------
SHIPPED_SEEDS = sorted(int(p.stem.rsplit("seed", 1)[1]) for p in policies_dir().glob("ppo_lag_case1_seed*.json"))


def test_ten_seeds_are_shipped_small_with_their_training_record():
    assert SHIPPED_SEEDS == list(range(10))  # the comparison's ten seeds
    for seed in SHIPPED_SEEDS:
        record = ShippedPolicy("ppo_lag_case1", seed).record
        assert (policies_dir() / f"ppo_lag_case1_seed{seed}.zip").stat().st_size < 400_000
        assert record["seed"] == seed and record["payload_choices"] == [0.0, 1.8]
        assert record["command"].startswith("ppc-gym train-rl") and record["sim_s"] > 0
        assert 0 <= record["unsafe_episodes"] <= record["episodes"]


def test_shipped_leaderboard_rows_are_the_shipped_policies_trained_on_its_training_payloads():
    """docs/results/tuners_case1 (the table docs/tuners.md quotes) was made with the policies shipped now: each
    seed's cost there is its record's plus the hand set's, and they trained on the comparison's payloads alone."""
    import csv

    from ppc_gym.data import data_dir

    shipped = data_dir("tuning").parent / "docs" / "results" / "tuners_case1"
    settings = json.loads((shipped / "settings.json").read_text())
    with open(shipped / "per_seed.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["tuner"] == "rl"]
    assert sorted({int(r["seed"]) for r in rows}) == SHIPPED_SEEDS
    hand = Hand().tune(TuningProblem(task=load_task("case1"), train_payloads=(0.0, 1.8), budget_sim_s=3000.0))
    for r in rows:
        record = ShippedPolicy("ppo_lag_case1", int(r["seed"])).record
        assert record["payload_choices"] == sorted(settings["train_payloads"])
        cost = record["sim_s"] + record["selection_sim_s"] + hand.sim_s
        assert float(r["tuning_sim_s"]) == pytest.approx(cost, rel=1e-12) and cost <= settings["budget_sim_s"]
        assert int(r["evaluations"]) == record["episodes"] + hand.evaluations


@pytest.mark.parametrize("seed", SHIPPED_SEEDS[:1])
def test_shipped_policy_runs_a_held_out_episode_as_recorded(seed):
    """The "rl" tuner loads the shipped policy; one held-out episode (2.2 kg, beyond any training payload)
    reproduces the worst |e|/w1 and cost written next to the policy when it was shipped."""
    problem = TuningProblem(task=load_task("case1"), train_payloads=(0.0, 1.8), budget_sim_s=600.0, seed=seed)
    tuned = ShippedRL().tune(problem)
    record = ShippedPolicy("ppo_lag_case1", seed).record
    hand = Hand().tune(problem)  # the gain set its corrections start from: its runs are part of the cost
    assert tuned.sim_s == pytest.approx(record["sim_s"] + record["selection_sim_s"] + hand.sim_s)
    assert tuned.unsafe_evaluations == record["unsafe_episodes"] + hand.unsafe_evaluations
    config = ShippedPolicy("ppo_lag_case1", seed).config()
    assert config["env_kwargs"]["payload_choices"] == [0.0, 1.8]
    env = evaluation_env(config, 2.2, **tuned.env_kwargs, terminate_on_bound=False, terminate_on_domain_violation=False)
    assert isinstance(env, DomainGuard) and tuned.wrap_env is not None  # the policy acts through the guard
    outcome = run_episode(tuned.policy, env)
    assert outcome["sim_s"] == pytest.approx(10.0, abs=0.002)
    assert outcome["worst_error_ratio"] == pytest.approx(record["held_out"]["2.2"]["worst_error_ratio"], rel=1e-6)
    assert outcome["episode_cost"] == record["held_out"]["2.2"]["episode_cost"] == 0  # never outside the domain


def _shelf_delay_policy():
    from ppc_gym.plant.sim import PlantOptions

    problem = TuningProblem(
        task=load_task("case2"),
        train_payloads=(0.0, 1.8),
        budget_sim_s=600.0,
        plant_options=PlantOptions(command_delay=True),
    )
    shipped = ShippedPolicy("ppo_lag_shelf_delay", 0)
    return shipped, ShippedRL().tune(problem)


def test_shelf_delay_policy_is_shipped_small_and_acts_on_the_delayed_plant():
    """The second training task, the shelf with the command delay: compare-tuners case2 --tune-variant delay
    loads the shipped policy (its record beside it) and it sets gains on the delayed plant through the guard."""
    shipped, tuned = _shelf_delay_policy()
    record = shipped.record
    assert (policies_dir() / "ppo_lag_shelf_delay_seed0.zip").stat().st_size < 400_000
    assert record["command"].startswith("ppc-gym train-rl --config ppo_lag_shelf_delay") and record["seed"] == 0
    assert record["env_kwargs"]["plant_options"]["command_delay"] == 1 and record["payload_choices"] == [0.0, 1.8]
    env = evaluation_env(shipped.config(), 2.2, **tuned.env_kwargs)
    assert isinstance(env, DomainGuard) and env.unwrapped.plant.options.command_delay
    obs, _ = env.reset(seed=0)
    action = tuned.policy(obs)
    assert action.shape == (21,) and np.all(np.abs(action) <= 1.0)
    _, _, _, _, info = env.step(action)
    assert info["cost"] == 0 and info["t"] == pytest.approx(0.05)


@pytest.mark.slow
def test_shelf_delay_policy_reruns_a_held_out_episode_as_recorded():
    shipped, tuned = _shelf_delay_policy()
    record = shipped.record
    env = evaluation_env(
        shipped.config(), 2.2, **tuned.env_kwargs, terminate_on_bound=False, terminate_on_domain_violation=False
    )
    outcome = run_episode(tuned.policy, env)
    assert outcome["worst_error_ratio"] == pytest.approx(record["held_out"]["2.2"]["worst_error_ratio"], rel=1e-6)
    assert outcome["episode_cost"] == record["held_out"]["2.2"]["episode_cost"]


def test_shipped_policy_refuses_other_training_payloads():
    problem = TuningProblem(task=load_task("case1"), train_payloads=(0.0, 1.1, 2.2), budget_sim_s=600.0, seed=0)
    with pytest.raises(ValueError, match=r"trained on payloads \[0.0, 1.8\] kg.*\[0.0, 1.1, 2.2\] kg"):
        ShippedRL().tune(problem)


@pytest.mark.slow
def test_a_simulated_seconds_budget_makes_training_reproducible(tmp_path):
    """Same seed, same simulated-seconds budget: the same policy (two processes, SubprocVecEnv)."""
    config = load_rl_config("ppo_lag_case1")
    config.update(sim_budget_s=120.0, eval_payloads=[], progress_payloads=[1.8], eval_freq=1000)
    models = [train(config, tmp_path / f"run{i}", progress=False, seed=3) for i in (0, 1)]
    records = [json.loads((tmp_path / f"run{i}" / "training.json").read_text()) for i in (0, 1)]
    assert (
        records[0]["timesteps"] == records[1]["timesteps"]
        and records[0]["episode_costs"] == records[1]["episode_costs"]
    )
    for a, b in zip(models[0].policy.parameters(), models[1].policy.parameters()):
        assert np.array_equal(a.detach().numpy(), b.detach().numpy())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ppo_lag_case1", "ppo_case1", "sac_lag_case1"])
def test_each_case1_setting_trains_a_minute(tmp_path, name):
    config = load_rl_config(name)
    config.update(wall_budget_s=60, eval_freq=2000)
    train(config, tmp_path, progress=False)
    record = json.loads((tmp_path / "training.json").read_text())
    assert record["stopped_by"].startswith("wall-clock") and record["episodes"] > 10


def test_rl_train_tuner_stays_within_the_simulated_budget(tmp_path):
    """The comparison's "rl-train" tuner: training on the problem's payloads only, its evaluations
    included, never past budget_sim_s."""
    from ppc_gym.tuning.rl import TrainRL

    problem = TuningProblem(
        task=load_task("case1"), train_payloads=(0.0, 1.8), budget_sim_s=285.0, seed=0, out_dir=tmp_path
    )
    tuned = TrainRL().tune(problem)
    hand = Hand().tune(problem)  # the base gain set's 24 runs (240 s) are spent first
    record = json.loads((tmp_path / "training.json").read_text())
    assert record["payload_choices"] == [0.0, 1.8] and record["eval_payloads"] == []
    assert record["progress_payloads"] == [0.0, 1.8] and record["selection_sim_s"] == record["eval_sim_s"] > 0
    assert tuned.sim_s == pytest.approx(record["sim_s"] + record["selection_sim_s"] + hand.sim_s)
    assert hand.sim_s < tuned.sim_s <= 285.0
    assert tuned.evaluations == record["episodes"] + hand.evaluations and tuned.progress[0][0] > hand.sim_s
    assert tuned.env_kwargs == {"decision_interval": 20}
    assert callable(tuned.policy)
    for budget, message in ((260.0, "sim_budget_s must exceed"), (200.0, "must exceed the 240 simulated s")):
        with pytest.raises(ValueError, match=message):
            TrainRL().tune(
                TuningProblem(
                    task=load_task("case1"), train_payloads=(0.0, 1.8), budget_sim_s=budget, out_dir=tmp_path / "s"
                )
            )


def test_without_the_rl_extra_the_rl_tuner_is_refused_naming_the_extra():
    """stable-baselines3 missing (the `rl` extra not installed): one clear error before any work."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['stable_baselines3'] = None\n"
        "from ppc_gym.tuning.tuners import make_tuner\n"
        "try:\n    make_tuner('rl')\nexcept ValueError as exc:\n    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "pip install 'ppc_gym[rl]'" in out.stdout, out.stderr[-1000:]


def test_env_workers_leave_ctrl_c_to_the_trainer():
    """Ctrl-C reaches every process of the terminal's group; the SubprocVecEnv workers ignore it (the
    trainer unwinds and closes them), instead of each dying with a traceback under a running step."""
    import os
    import signal
    import time

    from stable_baselines3.common.vec_env import SubprocVecEnv

    config = load_rl_config("ppo_lag_case1")
    venv = make_vec_env(config, seed=0)
    try:
        workers = venv
        while not isinstance(workers, SubprocVecEnv):
            workers = workers.venv
        venv.reset()
        for process in workers.processes:
            os.kill(process.pid, signal.SIGINT)
        time.sleep(0.5)
        assert all(process.is_alive() for process in workers.processes)
        venv.step(np.zeros((venv.num_envs, *venv.action_space.shape), dtype=np.float32))  # still stepping
    finally:
        venv.close()
