"""RL tuner: PPO(-Lagrangian) or SAC (stable-baselines3) learns to set the PPC gains a_j, c_j, w2_j while
the arm tracks.

Reads top to bottom: settings (rl-baselines3-zoo's hyperparameter format) -> vectorised envs ->
callbacks (held-out evaluation with best-model saving, budgets) -> training of one seed and of
several seeds -> learning curves -> evaluation run folders in the one result format -> the shipped
policies and the two tuners of `ppc-gym compare-tuners` ("rl": a shipped policy, "rl-train": train
within the comparison's budget).

A settings file holds one block named by the env id, read by rl-zoo3 as well
(`python -m rl_zoo3.train --algo ppo --env BaxterFreeSinePPC-v0 --gym-packages ppc_gym --conf-file
tuning/rl/ppo_lag_case1.yaml`), and a `ppc_gym:` block with what rl-zoo3 does not know (algorithm,
seeds, held-out evaluation payloads, budgets).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import json
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import gymnasium as gym
import numpy as np
from pydantic import ConfigDict, Field, create_model

try:  # here rather than at each use, so that a missing extra is one clear line before any work
    import stable_baselines3  # noqa: F401
except ImportError:  # pragma: no cover - depends on the install
    raise ImportError("RL training and the RL tuners need stable-baselines3: pip install 'ppc_gym[rl]'") from None

from ppc_gym.atomic import save_figure, write_text
from ppc_gym.config import shipped_yaml
from ppc_gym.data import data_dir
from ppc_gym.experiment import clearance_along, results_from_trace
from ppc_gym.results import write_run
from ppc_gym.settings import Count, NonNegative, NonNegativeInt, Positive, Settings, SettingsError
from ppc_gym.control.gain_sets import load_gain_set
from ppc_gym.tuning.tuners import Tuned, TuningProblem, found_by_hand, register, with_cost_of

ALGORITHMS = ("ppo", "sac")
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "env_kwargs", "env_wrapper", "vec_env_wrapper", "callback")
# Which evaluation picks best_model.zip: "train" (the training payloads, the only ones the constant-gain
# tuners of the comparison may run: a fair model selection) or "heldout" (eval_payloads).
SELECT_ON = ("train", "heldout")


class PPCGymSettings(Settings):
    """A settings file's `ppc_gym:` block: what rl-zoo3 does not know."""

    algo: Literal[ALGORITHMS] = "ppo"
    seeds: Annotated[list[NonNegativeInt], Field(min_length=1)] = [0]
    eval_payloads: list[NonNegative] = []  # kg, held out from training
    eval_freq: Count = 10000  # decisions between evaluations
    checkpoint_freq: Count = 50000
    wall_budget_s: Positive | None = None  # per seed
    sim_budget_s: Positive | None = None  # simulated seconds of training episodes
    # true: the evaluations on the payloads that pick best_model.zip (the training ones) spend sim_budget_s
    # too, as every run of a constant-gain tuner spends its budget; the held-out curve's never does
    sim_budget_counts_selection: bool = False
    progress_payloads: list[NonNegative] | None = None
    select_on: Literal[SELECT_ON] = "train"
    # s: evaluations (the EvalCallback's, the shipped record's, compare-tuners') run the policy through the
    # DomainGuard for this long, training does not (a DomainGuard in env_wrapper guards both)
    eval_guard_s: Positive | None = None


class ZooBlock(Settings):
    """rl-zoo3's block, named by the env id: the keys ppc_gym reads are checked; every other key is a
    hyperparameter of the algorithm (or an env_kwargs / wrapper / callback entry), passed on as it is."""

    model_config = ConfigDict(extra="allow")  # merged with Settings' (strict, frozen)
    n_envs: Count
    n_timesteps: Positive  # decisions; rl-zoo3's files write it as a float (!!float 2e5)
    policy: str = "MlpPolicy"


class _RLFileBlocks(Settings):
    ppc_gym: PPCGymSettings = PPCGymSettings()


# ----- settings -----------------------------------------------------------------------------------
def load_rl_config(name_or_path: str | Path = "ppo_lag_case1") -> dict:
    """Settings as one flat dict: env_id, algo, n_envs, total_timesteps, policy, hyperparams (the
    algorithm's keyword arguments), env_kwargs, env_wrapper / vec_env_wrapper / callback (rl-zoo3's
    `[{module.Class: kwargs}]` lists), seeds, seed (the first), eval_payloads, eval_freq, budgets."""
    path, raw = shipped_yaml("rl", name_or_path, "RL settings")
    env_ids = [k for k in raw if k != "ppc_gym"]
    if len(env_ids) != 1 or not isinstance(raw[env_ids[0]], dict):
        raise ValueError(
            f"{path}: expected one block of rl-zoo3 hyperparameters named by the env id "
            f"(and an optional 'ppc_gym:' block), got top-level keys {sorted(raw)}"
        )
    blocks = create_model("RLFile", __base__=_RLFileBlocks, zoo=(ZooBlock, Field(alias=env_ids[0])))
    checked = blocks.from_dict({**raw, "ppc_gym": raw.get("ppc_gym") or {}}, str(path))
    zoo, extra = {**raw[env_ids[0]], **checked.zoo.model_dump(include={"policy"})}, checked.ppc_gym.model_dump()
    if extra["select_on"] == "heldout" and not extra["eval_payloads"]:
        raise SettingsError(str(path), "ppc_gym.select_on", "'train' where no eval_payloads are given", "heldout")
    seeds = extra["seeds"]
    return {
        "path": str(path),
        "env_id": env_ids[0],
        "algo": extra["algo"],
        "n_envs": checked.zoo.n_envs,
        "total_timesteps": int(checked.zoo.n_timesteps),
        "policy": zoo["policy"],
        "hyperparams": {k: v for k, v in zoo.items() if k not in ZOO_KEYS},
        "env_kwargs": env_kwargs_from_file(zoo.get("env_kwargs"), path),
        "env_wrapper": zoo.get("env_wrapper") or [],
        "vec_env_wrapper": zoo.get("vec_env_wrapper") or [],
        "callback": zoo.get("callback") or [],
        **{k: extra[k] for k in PPCGymSettings.model_fields if k not in ("algo", "seeds")},
        "seeds": seeds,
        "seed": seeds[0],
    }


def env_kwargs_from_file(kwargs: dict | None, source="the RL settings") -> dict:
    """env_kwargs as gym.make takes them: a `plant_options` mapping (e.g. {command_delay: true}, as a YAML
    file or a training record holds it) becomes a PlantOptions."""
    from ppc_gym.plant.sim import PlantOptions

    kwargs = dict(kwargs or {})
    options = kwargs.get("plant_options")
    if isinstance(options, dict):
        try:
            kwargs["plant_options"] = PlantOptions(**options)
        except TypeError as exc:
            raise ValueError(
                f"{source}: plant_options must name PlantOptions fields "
                f"({sorted(PlantOptions.__dataclass_fields__)}), got {options} ({exc})"
            ) from None
    return kwargs


def env_kwargs_to_file(kwargs: dict) -> dict:
    """The inverse of env_kwargs_from_file, for JSON records."""
    from dataclasses import asdict

    options = kwargs.get("plant_options")
    return (
        {**kwargs, "plant_options": asdict(options)}
        if options is not None and not isinstance(options, dict)
        else dict(kwargs)
    )


def _class_specs(entries) -> list[tuple[type, dict]]:
    """rl-zoo3's wrapper / callback lists: 'module.Class' or {'module.Class': kwargs} -> (class, kwargs)."""
    specs = []
    for entry in entries if isinstance(entries, list) else [entries]:
        name, kwargs = (entry, {}) if isinstance(entry, str) else next(iter(entry.items()))
        module, _, attr = name.rpartition(".")
        try:
            specs.append((getattr(importlib.import_module(module), attr), dict(kwargs or {})))
        except (ImportError, AttributeError, ValueError) as exc:
            raise ValueError(f"cannot load {name!r} named in the RL settings ({exc})") from None
    return specs


def schedule_kwargs(config: dict) -> dict | None:
    """The StartupSchedule wrapper's settings in the config, or None if the policy sets raw gains."""
    from ppc_gym.tuning.rl_schedule import StartupSchedule

    for cls, kwargs in _class_specs(config["env_wrapper"]):
        if issubclass(cls, StartupSchedule):
            return kwargs
    return None


def guard_kwargs(config: dict) -> dict | None:
    """The settings of the DomainGuard the policy is evaluated through (the projection at every control
    step of the start-up): env_wrapper's (guarded training too), else eval_guard_s's, else None."""
    from ppc_gym.tuning.rl_schedule import DomainGuard

    for cls, kwargs in _class_specs(config["env_wrapper"]):
        if issubclass(cls, DomainGuard):
            return kwargs
    return None if config.get("eval_guard_s") is None else {"guard_s": float(config["eval_guard_s"])}


def _domain_guard():
    from ppc_gym.tuning.rl_schedule import DomainGuard

    return DomainGuard


def guarded(env: gym.Env, config: dict) -> gym.Env:
    """env inside the DomainGuard the config evaluates through, if any."""
    from ppc_gym.tuning.rl_schedule import DomainGuard

    kwargs = guard_kwargs(config)
    return env if kwargs is None else DomainGuard(env, **kwargs)


PAYLOAD_KWARGS = ("payload_kg", "payload_range", "payload_choices")  # how training draws its payload


def training_payload_choices(config: dict) -> list[float] | None:
    """The payloads training episodes are drawn from when the settings name them (payload_choices)."""
    choices = config["env_kwargs"].get("payload_choices")
    return None if choices is None else sorted(float(p) for p in choices)


def training_payload_range(config: dict) -> tuple[float, float]:
    """The span of the training payloads (a range, the choices' lowest and highest, or one payload)."""
    kwargs = config["env_kwargs"]
    choices = training_payload_choices(config)
    if choices is not None:
        return choices[0], choices[-1]
    if "payload_range" in kwargs:
        low, high = kwargs["payload_range"]
        return float(low), float(high)
    payload = float(kwargs.get("payload_kg", 0.0))
    return payload, payload


def check_held_out(config: dict) -> None:
    """The evaluation payloads must lie outside the training payloads (range or single payload)."""
    low, high = training_payload_range(config)
    seen = [p for p in config["eval_payloads"] if low <= float(p) <= high]
    if seen:
        raise ValueError(
            f"eval_payloads must be held out from training (outside {low:g}-{high:g} kg), got {seen} kg inside it"
        )


# ----- envs -----------------------------------------------------------------------------------------
def _env_id(config: dict) -> str:
    # "ppc_gym:ID" makes gym.make import ppc_gym (and register the ids) in each subprocess too
    return config["env_id"] if ":" in config["env_id"] else f"ppc_gym:{config['env_id']}"


def _wrap(env: gym.Env, config: dict) -> gym.Env:
    for cls, kwargs in _class_specs(config["env_wrapper"]):
        env = cls(env, **kwargs)
    return env


def make_vec_env(config: dict, seed: int | None = None, monitor_dir: Path | None = None):
    """n_envs monitored copies of the training env in subprocesses (one per core), seeded, wrapped as
    the settings say, and wrapped in VecCostPenalty (the Lagrangian, or lambda = 0 bookkeeping)."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from ppc_gym.envs.vector import SubprocVecEnv  # SB3's, but an env worker's error is raised here

    from ppc_gym.tuning.lagrangian import VecCostPenalty, find_cost_penalty

    vec_cls = SubprocVecEnv if config["n_envs"] > 1 else DummyVecEnv
    specs = _class_specs(config["env_wrapper"])

    def wrapper(env):
        if vec_cls is SubprocVecEnv:  # runs in the env worker: Ctrl-C reaches the whole terminal's process
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # group, and it is the trainer's to handle
        for cls, kwargs in specs:
            env = cls(env, **kwargs)
        return env

    envs = sb3_make_vec_env(
        _env_id(config),
        n_envs=config["n_envs"],
        seed=config["seed"] if seed is None else seed,
        env_kwargs=config["env_kwargs"],
        vec_env_cls=vec_cls,
        wrapper_class=wrapper,
        monitor_dir=None if monitor_dir is None else str(monitor_dir),
    )
    for cls, kwargs in _class_specs(config["vec_env_wrapper"]):
        envs = cls(envs, **kwargs)
    if find_cost_penalty(envs) is None:
        envs = VecCostPenalty(envs, lagrangian=False)
    return envs


def _evaluation_kwargs(config: dict) -> dict:
    """The settings' env_kwargs for an evaluation: no training payload, the whole reference."""
    return {k: v for k, v in config["env_kwargs"].items() if k not in (*PAYLOAD_KWARGS, "duration_s")}


def evaluation_env(config: dict, payload_kg: float, record_trace: bool = False, **overrides) -> gym.Env:
    """The plain env (no wrapper) at a fixed payload over the whole reference, as `compare-tuners` runs it."""
    kwargs = _evaluation_kwargs(config)
    return guarded(
        gym.make(_env_id(config), payload_kg=payload_kg, record_trace=record_trace, **{**kwargs, **overrides}), config
    )


def policy_for(model, config: dict, env: gym.Env):
    """obs -> action of the plain env `env` for a trained model (through the start-up schedule if any)."""
    from ppc_gym.tuning.rl_schedule import ScheduledPolicy, schedule_settings

    kwargs = schedule_kwargs(config)
    if kwargs is None:
        return lambda obs: model.predict(obs, deterministic=True)[0]
    return ScheduledPolicy(model, schedule_settings(env, **kwargs))


def run_episode(policy, env: gym.Env, seed: int = 0) -> dict:
    """One episode of a policy on a plain env: worst |e|/w1 (after t_u), episode cost and its parts."""
    obs, _ = env.reset(seed=seed)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        done = terminated or truncated
    return {
        "worst_error_ratio": float(max(info["max_error_ratio"])),
        "episode_cost": info["episode_cost"],
        "cost_parts": info["episode_cost_parts"],
        "terminated_by": info["terminated_by"],
        "sim_s": info["t"],
    }


def score_payloads(model, config: dict, payloads, seed: int = 0) -> dict:
    """Worst |e|/w1 over the payloads and their summed cost, one deterministic full episode each."""
    runs = {}
    for p in payloads:
        env = evaluation_env(config, float(p), terminate_on_bound=False, terminate_on_domain_violation=False)
        runs[float(p)] = run_episode(policy_for(model, config, env), env, seed)
        env.close()
    return {
        "worst_error_ratio": max(r["worst_error_ratio"] for r in runs.values()),
        "episode_cost": sum(r["episode_cost"] for r in runs.values()),
        "sim_s": sum(r["sim_s"] for r in runs.values()),
        "runs": runs,
    }


# ----- callbacks ------------------------------------------------------------------------------------
def _callbacks():
    from stable_baselines3.common.callbacks import BaseCallback

    from ppc_gym.tuning.lagrangian import find_cost_penalty

    class HeldOutEvalCallback(BaseCallback):
        """EvalCallback on held-out payloads: every eval_freq decisions one deterministic full episode per
        payload; the model with the lowest (unsafe, worst |e|/w1) is saved as best_model.zip. Also scores
        `progress_payloads` (the training ones) for a held-out-free progress curve. Logged as heldout/*."""

        def __init__(self, config: dict, out: Path, eval_payloads, progress_payloads=()):
            super().__init__()
            self.config, self.out, self.eval_freq = config, out, max(1, int(config["eval_freq"]) // config["n_envs"])
            self.eval_payloads, self.progress_payloads = list(eval_payloads), list(progress_payloads)
            self.select = self.config.get("select_on", "train") if self.eval_payloads else "train"
            self.eval_sim_s = self.selection_sim_s = 0.0  # all evaluations; those that pick the best model
            self.curve, self.best_key = [], None

        def _on_step(self) -> bool:
            if self.n_calls % self.eval_freq == 0:
                self.evaluate()
            return True

        def _on_training_end(self) -> None:
            if not self.curve or self.curve[-1]["timesteps"] != self.num_timesteps:
                self.evaluate()

        def evaluate(self) -> None:
            penalty = find_cost_penalty(self.training_env)
            row = {
                "timesteps": int(self.num_timesteps),
                "train_sim_s": penalty.sim_s,
                "episodes": penalty.episodes,
                "unsafe_episodes": penalty.unsafe_episodes,
                "lagrange_multiplier": penalty.multiplier.value,
                "wall_s": time.perf_counter() - self.start,
            }
            for name, payloads in (("heldout", self.eval_payloads), ("train", self.progress_payloads)):
                if payloads:
                    scored = score_payloads(self.model, self.config, payloads)
                    row[f"{name}_worst_error_ratio"], row[f"{name}_episode_cost"] = (
                        scored["worst_error_ratio"],
                        scored["episode_cost"],
                    )
                    self.eval_sim_s += scored["sim_s"]
                    self.selection_sim_s += scored["sim_s"] if name == self.select else 0.0
                    self.logger.record(f"{name}/worst_error_ratio", scored["worst_error_ratio"])
                    self.logger.record(f"{name}/episode_cost", scored["episode_cost"])
            row["eval_sim_s"], row["selection_sim_s"] = self.eval_sim_s, self.selection_sim_s
            self.curve.append(row)
            key = (row[f"{self.select}_episode_cost"] > 0, row[f"{self.select}_worst_error_ratio"])
            if self.best_key is None or key < self.best_key:
                self.best_key, self.best_row = key, row
                self.model.save(self.out / "best_model.zip")

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()

    class StopAtBudget(BaseCallback):
        """Ends training once the wall-clock or the simulated-seconds budget is spent; `reserve_s` of the
        simulated budget is kept for what may still run after a step (the last evaluation, the step)."""

        def __init__(self, wall_s: float | None, sim_s: float | None, evaluation=None, reserve_s: float = 0.0):
            super().__init__()
            self.wall_s, self.sim_s, self.evaluation, self.reason = wall_s, sim_s, evaluation, None
            self.reserve_s = float(reserve_s)

        def _on_training_start(self) -> None:
            self.start = time.perf_counter()

        def spent_sim_s(self) -> float:
            counted = self.evaluation is not None and self.evaluation.config["sim_budget_counts_selection"]
            extra = self.evaluation.selection_sim_s if counted else 0.0
            return find_cost_penalty(self.training_env).sim_s + extra

        def _on_step(self) -> bool:
            if self.wall_s is not None and time.perf_counter() - self.start >= self.wall_s:
                self.reason = f"wall-clock budget {self.wall_s:g} s"
            elif self.sim_s is not None and self.spent_sim_s() + self.reserve_s >= self.sim_s:
                self.reason = f"simulated-seconds budget {self.sim_s:g} s"
            return self.reason is None

    return HeldOutEvalCallback, StopAtBudget


# ----- training -----------------------------------------------------------------------------------------
def _algorithm(name: str):
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[name]


def train(config: dict, out: Path, progress: bool = True, seed: int | None = None):
    """Train one seed. Writes out/model.zip (final), best_model.zip (best held-out score),
    checkpoints/, tensorboard/, monitor/, training.json (seed, budgets spent, episodes, unsafe
    episodes, the held-out curve) and learning_curve.png; returns the final model."""
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from ppc_gym.tuning.lagrangian import SafetyLogger, find_cost_penalty

    seed = config["seed"] if seed is None else int(seed)
    check_held_out(config)
    out.mkdir(parents=True, exist_ok=True)
    envs = make_vec_env(config, seed, monitor_dir=out / "monitor")
    model = _algorithm(config["algo"])(
        config["policy"],
        envs,
        seed=seed,
        verbose=0,
        device="cpu",
        tensorboard_log=str(out / "tensorboard"),
        **config["hyperparams"],
    )
    HeldOutEval, StopAtBudget = _callbacks()
    low, high = training_payload_range(config)
    progress_payloads = config["progress_payloads"]
    if progress_payloads is None:
        progress_payloads = training_payload_choices(config) or sorted({low, high})
    evaluation = HeldOutEval(config, out, config["eval_payloads"], progress_payloads)
    budget = StopAtBudget(
        config["wall_budget_s"],
        config["sim_budget_s"],
        evaluation,
        _sim_reserve(config, progress_payloads) if config["sim_budget_counts_selection"] else 0.0,
    )
    extra = [cls(**kwargs) for cls, kwargs in _class_specs(config["callback"]) if cls is not SafetyLogger]
    checkpoints = CheckpointCallback(
        max(1, int(config["checkpoint_freq"]) // config["n_envs"]), str(out / "checkpoints"), name_prefix="model"
    )
    start = time.perf_counter()
    try:
        model.learn(
            total_timesteps=config["total_timesteps"],
            progress_bar=progress,
            tb_log_name="run",
            callback=CallbackList([SafetyLogger(), checkpoints, evaluation, budget, *extra]),
        )
    finally:  # also on Ctrl-C: the env workers (which leave Ctrl-C to this process) end here
        wall = time.perf_counter() - start
        penalty = find_cost_penalty(envs)
        envs.close()
    model.save(out / "model.zip")
    record = {
        "config": config["path"],
        "algo": config["algo"],
        "seed": seed,
        "env_id": config["env_id"],
        "payload_range": list(training_payload_range(config)),
        "payload_choices": training_payload_choices(config),
        "eval_payloads": config["eval_payloads"],
        "progress_payloads": progress_payloads,
        "timesteps": int(model.num_timesteps),
        "wall_s": wall,
        "sim_s": penalty.sim_s,
        "eval_sim_s": evaluation.eval_sim_s,
        "selection_sim_s": evaluation.selection_sim_s,
        "sim_budget_counts_selection": config["sim_budget_counts_selection"],
        "episodes": penalty.episodes,
        "unsafe_episodes": penalty.unsafe_episodes,
        "bound_episodes": penalty.bound_episodes,
        "episode_costs": penalty.episode_costs,
        "episode_bound_steps": penalty.episode_bound_steps,
        "stopped_by": budget.reason or "n_timesteps",
        "lagrange_multiplier": penalty.multiplier.history,
        # the kept model's score on the payloads that picked it, and on the held-out ones (None without any)
        "best": {
            **dict(zip(("unsafe", "worst_error_ratio"), evaluation.best_key)),
            "heldout_worst_error_ratio": evaluation.best_row.get("heldout_worst_error_ratio"),
        },
        "curve": evaluation.curve,
        "schedule": schedule_kwargs(config),
        "guard": guard_kwargs(config),
        "guard_in_training": any(issubclass(cls, _domain_guard()) for cls, _ in _class_specs(config["env_wrapper"])),
        "select_on": config.get("select_on", "train") if config["eval_payloads"] else "train",
        "env_kwargs": env_kwargs_to_file(config["env_kwargs"]),
    }
    write_text(out / "training.json", json.dumps(record, indent=2, default=_json_value))
    learning_curve([(seed, evaluation.curve, episode_log(out / "monitor"))], out / "learning_curve.png")
    return model


def _json_value(value):
    return float(value) if isinstance(value, (np.floating, np.integer, np.bool_)) else str(value)


def _sim_reserve(config: dict, progress_payloads) -> float:
    """Simulated seconds that may still run once the budget check passes: one evaluation (a full run
    per payload) and one step of every env (at most a whole training episode each)."""
    env = evaluation_env(config, 0.0)
    full = float(env.unwrapped.reference.duration)
    env.close()
    train_s = float(config["env_kwargs"].get("duration_s") or full)
    reserve = len(set(progress_payloads) | set(config["eval_payloads"])) * full + config["n_envs"] * train_s
    if config["sim_budget_s"] is not None and config["sim_budget_s"] <= reserve:
        raise ValueError(
            f"sim_budget_s must exceed {reserve:g} simulated s (one evaluation and one step of "
            f"every env), got {config['sim_budget_s']:g}"
        )
    return reserve


def train_seeds(config: dict, out: Path, progress: bool = True) -> dict:
    """Train every seed of the settings (one after another, each on n_envs cores) into out/seedK/;
    writes out/summary.json with the median and spread over seeds of the kept models' worst |e|/w1 on the
    payloads that picked them (`picked_on`) and on the held-out ones, and out/learning_curve.png with every
    seed's curve."""
    rows = []
    for seed in config["seeds"]:
        train(config, out / f"seed{seed}", progress=progress, seed=seed)
        rows.append(json.loads((out / f"seed{seed}" / "training.json").read_text()))
    summary = {"seeds": config["seeds"], "picked_on": rows[0]["select_on"]}
    for scores in ("worst_error_ratio", "heldout_worst_error_ratio"):
        values = [r["best"][scores] for r in rows]
        summary[scores] = values if None not in values else None
        summary[f"{scores}_spread"] = None if None in values else _spread(values)
    summary.update(
        {
            "unsafe_best": [r["best"]["unsafe"] for r in rows],
            "wall_s": [r["wall_s"] for r in rows],
            "sim_s": [r["sim_s"] for r in rows],
            "episodes": [r["episodes"] for r in rows],
            "unsafe_episodes": [r["unsafe_episodes"] for r in rows],
            "eval_payloads": config["eval_payloads"],
        }
    )
    write_text(out / "summary.json", json.dumps(summary, indent=2, default=float))
    learning_curve(
        [(r["seed"], r["curve"], episode_log(out / f"seed{r['seed']}" / "monitor")) for r in rows],
        out / "learning_curve.png",
    )
    return summary


def _spread(values) -> dict[str, float]:
    return {"median": float(np.median(values)), "min": float(np.min(values)), "max": float(np.max(values))}


def episode_log(monitor_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    """(returns, lengths) of all envs' episodes in the order they ended, from SB3's monitor files
    (a '#' JSON line, then columns r, l, t)."""
    tables = [
        np.atleast_1d(np.genfromtxt(f, delimiter=",", skip_header=1, names=True))
        for f in sorted(monitor_dir.glob("*.monitor.csv"))
    ]
    tables = [t for t in tables if t.size]
    if not tables:
        return np.zeros(0), np.zeros(0)
    table = np.concatenate(tables)
    order = np.argsort(table["t"], kind="stable")
    return table["r"][order], table["l"][order]


def learning_curve(seeds: list[tuple[int, list[dict], tuple]], path: Path) -> Path:
    """Per seed: training episode return against episode, and the held-out worst |e|/w1 (bound at 1)
    against the simulated seconds of training."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(6.5, 6))
    for index, (seed, curve, (returns, _)) in enumerate(seeds):
        color = f"C{index}"  # one colour per seed in both panels
        if returns.size:
            window = max(1, len(returns) // 20)
            axes[0].plot(
                np.arange(window - 1, len(returns)),
                np.convolve(returns, np.ones(window) / window, "valid"),
                color=color,
                label=f"seed {seed} (mean of {window})",
            )
        for name, style in (("heldout", "-o"), ("train", ":x")):
            key = f"{name}_worst_error_ratio"
            points = [(row["train_sim_s"], row[key]) for row in curve if key in row]
            if points:
                axes[1].plot(*zip(*points), style, color=color, ms=3, label=f"seed {seed}, {name} payloads")
    axes[0].set(xlabel="training episode", ylabel="episode return")
    axes[1].axhline(1.0, color="r", lw=0.8)
    axes[1].set(xlabel="simulated seconds of training", ylabel="worst |e|/w1 (deterministic)")
    for ax in axes:
        ax.legend(fontsize=7)
    axes[0].set_title("RL tuning the PPC gains")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


# ----- evaluation run folders ---------------------------------------------------------------------------
def evaluate(model, config: dict, payload_kg: float, out: Path, seed: int = 0, label: str = "rl_ppo") -> dict:
    """One deterministic episode of the policy at a fixed payload over the whole reference, written as
    a run folder (nothing but a halt or contact ends it early, as for a constant gain set)."""
    env = evaluation_env(
        config, payload_kg, record_trace=True, terminate_on_bound=False, terminate_on_domain_violation=False
    )
    outcome = run_episode(policy_for(model, config, env), env, seed)
    core = env.unwrapped
    trace = core.trace()
    trace.clearance = clearance_along(core.task, trace)
    results = results_from_trace(
        core.task, trace, core.plant, core.law, core.w1, label, payload_kg, seed, duration_s=core.reference.duration
    )
    results["terminated_by"] = outcome["terminated_by"]
    results["episode_cost"] = outcome["cost_parts"]
    results["params"]["policy"] = {
        "algorithm": config["algo"].upper(),
        "config": config["path"],
        "schedule": schedule_kwargs(config),
    }
    env.close()
    write_run(out, results, trace.arrays())
    return results


def evaluate_seeds(config: dict, out: Path, seed: int = 0) -> tuple[list[float], list[tuple[dict, Path]]]:
    """Each trained seed's best model (out/seedK/best_model.zip) on the training range's ends and the held-out
    payloads, one run folder each under out/evaluation/ (`evaluate`).

    Parameters
    ----------
    config : dict
        The RL settings the seeds were trained with (`load_rl_config`).
    out : Path
        The folder `train_seeds` wrote.
    seed : int
        Seed of the evaluation episodes.

    Returns
    -------
    payloads : list of float
        The payloads run, kg, sorted.
    rows : list of (dict, Path)
        Each episode's results and its run folder, as `runs.compare` takes them (`extra_rows`).
    """
    low, high = training_payload_range(config)
    payloads = sorted({low, high, *config["eval_payloads"]})
    algo, rows = _algorithm(config["algo"]), []
    for trained in config["seeds"]:
        model = algo.load(out / f"seed{trained}" / "best_model.zip", device="cpu")
        label = f"rl_{config['algo']}_seed{trained}"
        for p in payloads:
            folder = out / "evaluation" / f"{label}_{p:g}kg"
            rows.append((evaluate(model, config, p, folder, seed=seed, label=label), folder))
    return payloads, rows


# ----- shipped policies and the tuners of the comparison ---------------------------------------------------
# (task name, plant variant tuned on) -> settings whose policies are shipped in tuning/rl/policies/
SHIPPED = {("case1", "ideal"): "ppo_lag_case1", ("case2", "delay"): "ppo_lag_shelf_delay"}


def plant_variant(options) -> str:
    """'ideal', 'delay' (the one-step command delay) or 'custom', for PlantOptions or their record."""
    from ppc_gym.plant.sim import PlantOptions

    from ppc_gym.plant.conditions import RandomisedPlant

    if isinstance(options, dict):
        options = RandomisedPlant.from_record(options)
    if isinstance(options, RandomisedPlant):
        return "randomised"
    if options is None or options == PlantOptions():
        return "ideal"
    return "delay" if options == PlantOptions(command_delay=True) else "custom"


def shipped_name(task_name: str, plant_options=None) -> str | None:
    """The settings name of the policies shipped for a task tuned on a plant, or None."""
    return SHIPPED.get((task_name, plant_variant(plant_options)))


def policies_dir() -> Path:
    return data_dir("tuning") / "rl" / "policies"


@dataclass
class ShippedPolicy:
    """A trained policy shipped in tuning/rl/policies/NAME_seedK.zip with NAME_seedK.json beside it
    (training command, seed, payload range, simulated seconds, episodes, unsafe episodes)."""

    name: str
    seed: int

    @property
    def record(self) -> dict:
        path = policies_dir() / f"{self.name}_seed{self.seed}.json"
        if not path.exists():
            shipped = sorted(p.stem for p in policies_dir().glob("*.json"))
            raise FileNotFoundError(f"no shipped policy {self.name} for seed {self.seed}; shipped: {shipped}")
        return json.loads(path.read_text())

    def load(self):
        record = self.record
        return _algorithm(record["algo"]).load(policies_dir() / f"{self.name}_seed{self.seed}.zip", device="cpu")

    def config(self) -> dict:
        """The settings the policy was trained with: the shipped YAML's, with the env settings and the
        schedule taken from the record (so a later edit of the YAML cannot change how the policy acts)."""
        record, config = self.record, load_rl_config(self.name)
        config["env_kwargs"] = env_kwargs_from_file(record["env_kwargs"], f"the record of {self.name}")
        config["env_wrapper"] = (
            [{"ppc_gym.tuning.rl_schedule.DomainGuard": record["guard"]}] if record.get("guard") else []
        ) + (
            [{"ppc_gym.tuning.rl_schedule.StartupSchedule": record["schedule"]}]
            if record["schedule"] is not None
            else []
        )
        return config

    def policy(self, config: dict | None = None):
        """obs -> action of the plain env of the record's settings."""
        config = config or self.config()
        env = evaluation_env(config, 0.0)
        policy = policy_for(self.load(), config, env)
        env.close()
        return policy

    # ----- the user's path: load_policy(name, seed) -> make_env -> predict (docs/rl.md) ---------------
    @functools.cached_property
    def model(self):
        """The trained model (stable-baselines3), loaded once."""
        return self.load()

    @functools.cached_property
    def _config(self) -> dict:
        return self.config()

    def make_env(self, payload_kg: float, plant_options=None, record_trace: bool = False, **overrides) -> gym.Env:
        """The env the policy acts on, as `compare-tuners` and the leaderboard run it: one whole run of the
        task's reference at a fixed payload (kg), nothing but a halt or a contact ending it early, on the
        plant it was trained on (or `plant_options`, a PlantOptions), through the wrappers it needs
        (DomainGuard, then StartupSchedule outermost), which env.spec.additional_wrappers records.
        `overrides` are gym.make kwargs; an env the policy was not trained for is refused (check_env)."""
        from ppc_gym.tuning.rl_schedule import StartupSchedule

        config = self._config
        kwargs = {**UNTERMINATED, **overrides}
        if plant_options is not None:
            kwargs["plant_options"] = plant_options
        env = evaluation_env(config, float(payload_kg), record_trace=record_trace, **kwargs)
        schedule = schedule_kwargs(config)
        env = env if schedule is None else StartupSchedule(env, **schedule)
        try:
            self.check_env(env)
        except ValueError:
            env.close()
            raise
        return env

    def predict(self, obs) -> np.ndarray:
        """The deterministic action for an observation of the env from make_env (or one check_env accepts)."""
        obs = np.asarray(obs, dtype=np.float32)
        shape = self.model.observation_space.shape
        if obs.shape != shape:
            raise ValueError(
                f"{self.name} seed {self.seed}: an observation of shape {obs.shape}, the policy's env ({self._config['env_id']}) gives "
                f"{shape}; make the env with policy.make_env(payload_kg=...)"
            )
        n = self.model.action_space.shape[0] // 3
        if schedule_kwargs(self._config) is not None and obs[7 * n] != 0:  # StartupSchedule zeroes the phase
            raise ValueError(
                f"{self.name} seed {self.seed}: this observation has the phase t/T = {obs[7 * n]:.3g}, which the StartupSchedule the "
                "policy acts through sets to 0: it comes from an env without that wrapper (an action of this "
                "policy is a correction of a gain set, not gains); make the env with policy.make_env(payload_kg=...)"
            )
        return self.model.predict(obs, deterministic=True)[0]

    def needed_wrappers(self) -> list[tuple[type, dict]]:
        """The wrappers the policy acts through, innermost first, with their settings."""
        from ppc_gym.tuning.rl_schedule import DomainGuard, StartupSchedule

        config, needed = self._config, []
        if guard_kwargs(config) is not None:
            needed.append((DomainGuard, guard_kwargs(config)))
        if schedule_kwargs(config) is not None:
            needed.append((StartupSchedule, schedule_kwargs(config)))
        return needed

    @functools.cached_property
    def _trained_env(self) -> dict:
        """What the env the policy trained on fixes for its actions and observations."""
        env = evaluation_env(self._config, 0.0)
        core = env.unwrapped
        trained = {
            "env id": core.task.id,
            "decision_interval": core.decision_interval,
            "decision": core.decision,
            "gain ranges": {g: core.gain_space.ranges[g].tolist() for g in core.gain_space.ranges},
        }
        env.close()
        return trained

    def check_env(self, env: gym.Env) -> None:
        """Raise ValueError naming every way `env` differs from the env the policy was trained for: env id,
        decision interval or mode, gain ranges (what an action means), observation or action shape, and the
        wrappers it needs (missing, with other settings, or in another order). The payload and the plant
        may differ (the comparison's held-out payloads and plant variants)."""
        core, trained = env.unwrapped, self._trained_env
        differences = []
        seen = {
            "env id": core.task.id if hasattr(core, "task") else env.spec.id if env.spec else type(core).__name__,
            "decision_interval": getattr(core, "decision_interval", None),
            "decision": getattr(core, "decision", None),
        }
        for key, value in seen.items():
            if value != trained[key]:
                differences.append(f"{key} {value!r}, trained with {trained[key]!r}")
        if seen["env id"] == trained["env id"] and hasattr(core, "gain_space"):
            ranges = {g: core.gain_space.ranges[g].tolist() for g in core.gain_space.ranges}
            for g, r in ranges.items():
                if r != trained["gain ranges"][g]:
                    differences.append(f"{g}_range {r}, trained with {trained['gain ranges'][g]}")
        for name, space, want in (
            ("observation", env.observation_space, self.model.observation_space),
            ("action", env.action_space, self.model.action_space),
        ):
            if getattr(space, "shape", None) != want.shape:
                differences.append(f"{name} shape {getattr(space, 'shape', None)}, trained with {want.shape}")
        differences += _wrapper_differences(env, self.needed_wrappers())
        if differences:
            raise ValueError(
                f"{self.name} seed {self.seed} was not trained for this env: {'; '.join(differences)}. "
                f"ppc_gym.load_policy({self.name!r}, seed={self.seed}).make_env(payload_kg=...) makes its env"
            )

    def run_episode(self, env: gym.Env, seed: int = 0) -> dict:
        """One episode on `env` (checked first): worst |e|/w1 after t_u, episode cost and its parts."""
        self.check_env(env)
        return run_episode(self.predict, env, seed)

    def export_rl_zoo3(self, folder: str | Path, exp_id: int | None = None) -> Path:
        """Write the policy in rl-zoo3's layout under `folder` (exp_id: the seed + 1 by default), so that
        `python -m rl_zoo3.enjoy --algo ALGO --env ENV_ID --gym-packages ppc_gym -f FOLDER --exp-id ID
        --no-render --env-kwargs payload_kg:1.5` runs it as make_env does: FOLDER/ALGO/ENV_ID_ID/ENV_ID.zip
        (the model), and in FOLDER/ALGO/ENV_ID_ID/ENV_ID/ config.yml (the hyperparameters, with the wrappers
        as env_wrapper: DomainGuard, then StartupSchedule), env_kwargs.yml and args.yml (make_env's gym.make
        kwargs but the payload). No Lagrangian VecCostPenalty: enjoy's rewards are the env's. Beside them,
        train.yml: the training settings in rl-zoo3's hyperparameter format (a block named by the env id:
        the record's env settings and StartupSchedule, the shipped YAML's hyperparameters, VecCostPenalty
        and SafetyLogger), for `python -m rl_zoo3.train ... --conf-file .../train.yml`, whose episodes then
        last the training's (max_episode_steps of the StartupSchedule); not written where the env settings
        hold a plant_options, which rl-zoo3 cannot pass. Returns the run folder."""
        import shutil

        import yaml

        config, record = self._config, self.record
        env_id = config["env_id"].split(":")[-1]
        exp_id = self.seed + 1 if exp_id is None else int(exp_id)
        run = Path(folder) / record["algo"] / f"{env_id}_{exp_id}"
        params = run / env_id
        params.mkdir(parents=True, exist_ok=True)
        shipped = policies_dir() / f"{self.name}_seed{self.seed}"
        shutil.copyfile(shipped.with_suffix(".zip"), run / f"{env_id}.zip")
        shutil.copyfile(shipped.with_suffix(".json"), run / f"{self.name}_seed{self.seed}.json")
        env_kwargs = {**_evaluation_kwargs(config), **UNTERMINATED}  # PlantOptions stays a tagged object
        hyperparams = {
            "policy": config["policy"],
            "n_envs": config["n_envs"],
            "n_timesteps": float(config["total_timesteps"]),
            **config["hyperparams"],
            "env_kwargs": env_kwargs,
            "env_wrapper": config["env_wrapper"],
            "normalize": False,
        }
        args = {
            "algo": record["algo"],
            "env": env_id,
            "env_kwargs": env_kwargs,
            "gym_packages": ["ppc_gym"],
            "seed": self.seed,
            "shipped_policy": f"{self.name}_seed{self.seed}",
            "command": record["command"],
        }
        for file, content in (("config.yml", hyperparams), ("env_kwargs.yml", env_kwargs), ("args.yml", args)):
            write_text(params / file, yaml.dump(content, sort_keys=False))  # rl-zoo3 reads them unsafe
        train = self._rl_zoo3_training()
        if train is not None:  # read with yaml.safe_load by rl_zoo3.train
            head = (
                f"# {self.name} seed {self.seed}'s training settings in rl-zoo3's format:\n"
                f"#   python -m rl_zoo3.train --algo {record['algo']} --env {env_id} --gym-packages ppc_gym "
                f"--conf-file {params / 'train.yml'}\n"
            )
            write_text(params / "train.yml", head + yaml.safe_dump({env_id: train}, sort_keys=False))
        return run

    def _rl_zoo3_training(self) -> dict | None:
        """The block of rl-zoo3 hyperparameters the policy was trained with (None: its env settings hold a
        plant_options, an object rl-zoo3 cannot pass through YAML)."""
        config, record = self._config, self.record
        if "plant_options" in record["env_kwargs"]:
            return None
        wrappers = (
            [{"ppc_gym.tuning.rl_schedule.DomainGuard": record["guard"]}] if record.get("guard_in_training") else []
        )
        if record["schedule"] is not None:
            wrappers.append({"ppc_gym.tuning.rl_schedule.StartupSchedule": record["schedule"]})
        return {
            "n_envs": config["n_envs"],
            "n_timesteps": float(config["total_timesteps"]),
            "policy": config["policy"],
            **config["hyperparams"],
            "env_kwargs": dict(record["env_kwargs"]),
            "env_wrapper": wrappers,
            "vec_env_wrapper": config["vec_env_wrapper"],
            "callback": config["callback"],
        }


UNTERMINATED = {"terminate_on_bound": False, "terminate_on_domain_violation": False}  # the comparison's runs


def export_rl_zoo3(folder: str | Path, names=None) -> list[Path]:
    """Every shipped policy (or those named NAME or NAME_seedK) in rl-zoo3's layout under folder."""
    stems = sorted(p.stem for p in policies_dir().glob("*_seed*.json"))
    wanted = stems if names is None else [s for s in stems if s in names or s.rsplit("_seed", 1)[0] in names]
    unknown = sorted(set(names or ()) - {s for s in stems} - {s.rsplit("_seed", 1)[0] for s in stems})
    if unknown:
        raise ValueError(f"no shipped policy {unknown}; shipped: {stems}")
    runs = []
    for stem in wanted:
        name, seed = stem.rsplit("_seed", 1)
        runs.append(ShippedPolicy(name, int(seed)).export_rl_zoo3(folder))
    return runs


def _settings_of(cls: type, kwargs: dict) -> dict:
    """A wrapper's constructor settings with its defaults filled in."""
    bound = inspect.signature(cls.__init__).bind_partial(None, None, **kwargs)
    bound.apply_defaults()
    return {k: v for k, v in bound.arguments.items() if k not in ("self", "env")}


def _wrapper_differences(env: gym.Env, needed: list[tuple[type, dict]]) -> list[str]:
    """How the wrappers of `env` among the needed ones' classes differ from those (innermost first)."""
    classes = tuple(cls for cls, _ in needed)
    found, layer = [], env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, classes):
            found.append((type(layer), _settings_of(type(layer), getattr(layer, "_saved_kwargs", {}))))
        layer = layer.env
    found.reverse()
    want = [(cls, _settings_of(cls, kwargs)) for cls, kwargs in needed]
    if found == want:
        return []

    def shown(specs):
        return (
            " around ".join(
                f"{c.__name__}({', '.join(f'{k}={v!r}' for k, v in kw.items())})" for c, kw in reversed(specs)
            )
            or "none"
        )

    missing = [c.__name__ for c, _ in want if c not in {f for f, _ in found}]
    why = f"missing {', '.join(missing)}; " if missing else ""
    return [f"{why}wrappers {shown(found)}, trained with {shown(want)}"]


def load_policy(name: str = "ppo_lag_case1", seed: int = 0) -> ShippedPolicy:
    """A shipped policy (tuning/rl/policies/NAME_seedK.zip and .json): `policy.make_env(payload_kg=1.5)`
    gives the env it acts on as the leaderboard ran it, `policy.predict(obs)` its deterministic action."""
    policy = ShippedPolicy(str(name), int(seed))
    policy.record  # noqa: B018 - an unknown name or seed is refused here, listing the shipped ones
    return policy


def ship_policy(seed_dir: Path, config: dict, command: str, held_out_payloads=(), name: str | None = None) -> Path:
    """Copy a trained seed's best model into tuning/rl/policies/NAME_seedK.zip and write NAME_seedK.json
    beside it: the training command, seed, payload range, simulated seconds, episodes and unsafe
    episodes of its training, its held-out-free progress curve, and its deterministic worst |e|/w1
    and cost at `held_out_payloads` (measured here, on the plain env over the whole run)."""
    import shutil

    record = json.loads((seed_dir / "training.json").read_text())
    name = name or Path(config["path"]).stem
    target = policies_dir() / f"{name}_seed{record['seed']}"
    target.parent.mkdir(parents=True, exist_ok=True)
    model = _algorithm(config["algo"]).load(seed_dir / "best_model.zip", device="cpu")
    scored = score_payloads(model, config, held_out_payloads)["runs"] if held_out_payloads else {}
    shutil.copyfile(seed_dir / "best_model.zip", target.with_suffix(".zip"))
    shipped = {
        "name": name,
        "command": command,
        **{
            k: record[k]
            for k in (
                "algo",
                "seed",
                "env_id",
                "payload_range",
                "payload_choices",
                "eval_payloads",
                "timesteps",
                "wall_s",
                "sim_s",
                "eval_sim_s",
                "selection_sim_s",
                "episodes",
                "unsafe_episodes",
                "stopped_by",
                "best",
                "schedule",
                "env_kwargs",
            )
        },
        "select_on": record.get("select_on", "heldout" if record["eval_payloads"] else "train"),
        "guard": guard_kwargs(config),
        "guard_in_training": record.get("guard_in_training"),
        "bound_episodes": record.get("bound_episodes"),
        "progress": progress_of(record),
        "lagrange_multiplier_final": (record["lagrange_multiplier"] or [None])[-1],
        "held_out": {
            f"{p:g}": {k: r[k] for k in ("worst_error_ratio", "episode_cost", "cost_parts")} for p, r in scored.items()
        },
    }
    write_text(target.with_suffix(".json"), json.dumps(shipped, indent=2, default=_json_value))
    return target.with_suffix(".zip")


def _policy_env_kwargs(config: dict) -> dict:
    """Env settings the policy needs (its decision interval and gain ranges), without training-only ones."""
    skip = (
        *PAYLOAD_KWARGS,
        "duration_s",
        "terminate_on_bound",
        "terminate_on_domain_violation",
        "plant_options",
    )  # the comparison sets the plant of each evaluation itself
    return {k: v for k, v in config["env_kwargs"].items() if k not in skip}


def _guard_of(config: dict):
    """env -> env: the DomainGuard the policy trained with (None without one)."""
    from ppc_gym.tuning.rl_schedule import DomainGuard

    kwargs = guard_kwargs(config)
    return None if kwargs is None else functools.partial(DomainGuard, **kwargs)


def _check_task(problem: TuningProblem, config: dict) -> None:
    if problem.task.id != config["env_id"]:
        raise ValueError(
            f"RL settings {config['path']} train {config['env_id']}, the problem's task is {problem.task.id}"
        )


@register("rl")
class ShippedRL:
    """The policy shipped for the task and seed (trained before the comparison; its training cost is
    the one recorded next to it). Refuses a problem whose training payloads differ from its own."""

    stochastic = True

    def tune(self, problem: TuningProblem) -> Tuned:
        name = shipped_name(problem.task.name, problem.plant_options)
        if name is None:
            raise ValueError(
                f"no RL policy is shipped for task {problem.task.name} tuned on the "
                f"{plant_variant(problem.plant_options)} plant; shipped for (task, plant) {sorted(SHIPPED)}"
            )
        seeds = sorted(int(p.stem.rsplit("_seed", 1)[1]) for p in policies_dir().glob(f"{name}_seed*.json"))
        if problem.seed not in seeds:
            raise ValueError(
                f"the {name} policy is shipped for seeds {seeds}, not seed {problem.seed}; "
                f"run the comparison with --seeds {','.join(map(str, seeds))}"
            )
        shipped = ShippedPolicy(name, problem.seed)
        record = shipped.record
        wanted = sorted(set(map(float, problem.train_payloads)))
        trained_on = record.get("payload_choices")  # None: drawn from a range, which no constant tuner had
        if trained_on is None or not np.array_equal(wanted, trained_on):
            seen = trained_on or f"{record['payload_range'][0]:g}-{record['payload_range'][1]:g} (a range)"
            raise ValueError(
                f"the shipped policy {name} seed {problem.seed} was trained on payloads {seen} kg, the "
                f"problem's training payloads are {wanted} kg; train one with the rl-train tuner"
            )
        config = shipped.config()
        _check_task(problem, config)
        return _with_base_cost(
            Tuned(
                policy=shipped.policy(config),
                env_kwargs=_policy_env_kwargs(config),
                wrap_env=_guard_of(config),
                sim_s=record["sim_s"] + record["selection_sim_s"],
                wall_s=record["wall_s"],
                evaluations=record["episodes"],
                unsafe_evaluations=record["unsafe_episodes"],
                bound_evaluations=record.get("bound_episodes"),
                progress=[tuple(p) for p in record["progress"]],
                notes=f"shipped {record['algo'].upper()} policy {name} seed {problem.seed} "
                f"({record['command']}); cost of its training, not spent in this comparison",
            ),
            config,
            problem,
        )


def base_cost(config: dict, problem: TuningProblem) -> Tuned | None:
    """The cost of the gain set the policy's corrections start from (the runs its file records), or None."""
    schedule = schedule_kwargs(config) or {}
    name = schedule.get("base_gains")
    return None if name is None else found_by_hand(load_gain_set(name), problem.task)


def _with_base_cost(tuned: Tuned, config: dict, problem: TuningProblem) -> Tuned:
    """Training's cost plus its base gain set's: the policy's budget is the two together."""
    base = base_cost(config, problem)
    return tuned if base is None else with_cost_of(base, tuned)


@register("rl-train")
class TrainRL:
    """Train within the problem's simulated-seconds budget on its training payloads only (the payload
    drawn per episode from their range); the evaluation that picks the best model runs on the
    training payloads too and counts towards the budget."""

    stochastic = True
    settings = "ppo_lag_case1"
    task_settings = {"pick": "ppo_lag_pick"}  # tasks with settings of their own and no shipped policy

    def tune(self, problem: TuningProblem) -> Tuned:
        if plant_variant(problem.plant_options) == "randomised":  # the env holds one plant for all its episodes
            raise ValueError(
                "rl-train tunes on one plant variant; the randomised plant (--tune-variant randomised) is drawn "
                "per trial by the gain searches (optuna, optuna-plain, optuna-cmaes, ...): leave rl-train out"
            )
        name = shipped_name(problem.task.name, problem.plant_options)
        config = load_rl_config(name or self.task_settings.get(problem.task.name, self.settings))
        _check_task(problem, config)
        if problem.plant_options is not None:
            config["env_kwargs"]["plant_options"] = problem.plant_options
        for key in PAYLOAD_KWARGS:
            config["env_kwargs"].pop(key, None)
        config["env_kwargs"]["payload_choices"] = sorted(set(problem.train_payloads))  # those payloads alone
        base = base_cost(config, problem)
        budget = float(problem.budget_sim_s) - (0.0 if base is None else base.sim_s)
        if not budget > 0:
            raise ValueError(
                f"budget_sim_s must exceed the {base.sim_s:g} simulated s its base gain set "
                f"{base.gains.name} cost, got {problem.budget_sim_s:g}"
            )
        config.update(
            eval_payloads=[],
            progress_payloads=sorted(set(problem.train_payloads)),
            sim_budget_s=budget,
            sim_budget_counts_selection=True,
            seed=problem.seed,
        )
        out = Path(problem.out_dir or Path("runs") / f"rl_train_seed{problem.seed}")
        start = time.perf_counter()
        train(config, out, progress=False, seed=problem.seed)
        record = json.loads((out / "training.json").read_text())
        best = _algorithm(config["algo"]).load(out / "best_model.zip", device="cpu")
        env = evaluation_env(config, 0.0)
        policy = policy_for(best, config, env)
        env.close()
        trained = Tuned(
            policy=policy,
            env_kwargs=_policy_env_kwargs(config),
            wrap_env=_guard_of(config),
            sim_s=record["sim_s"] + record["selection_sim_s"],
            wall_s=time.perf_counter() - start,
            evaluations=record["episodes"],
            unsafe_evaluations=record["unsafe_episodes"],
            bound_evaluations=record["bound_episodes"],
            progress=progress_of(record),
            notes=f"{config['algo'].upper()} trained here, stopped by {record['stopped_by']}",
        )
        return _with_base_cost(trained, config, problem)


def progress_of(record: dict) -> list[tuple[float, float]]:
    """(simulated seconds so far, best worst |e|/w1 on the training payloads so far: no held-out payload
    enters it); the seconds of the evaluations that pick the model (on training payloads) count."""
    best, progress = float("inf"), []
    for row in record["curve"]:
        if "train_worst_error_ratio" in row:
            best = min(best, row["train_worst_error_ratio"])
        progress.append((row["train_sim_s"] + row["selection_sim_s"], best))
    return progress
