"""The RL settings files: rl-baselines3-zoo's hyperparameter block and the `ppc_gym:` block (algorithm, seeds,
held-out payloads, budgets), read through the one settings layer; what the env of a settings file is made with."""

from __future__ import annotations

import importlib
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Literal

import gymnasium as gym
from pydantic import ConfigDict, Field, create_model

from ppc_gym.config import shipped_yaml
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.settings import Count, NonNegative, NonNegativeInt, Positive, Settings, SettingsError
from ppc_gym.tuning.rl_schedule import DomainGuard, StartupSchedule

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


def load_rl_config(name_or_path: str | Path = "ppo_lag_case1") -> dict:
    """Settings as one flat dict: env_id, algo, n_envs, total_timesteps, policy, hyperparams (the
    algorithm's keyword arguments), env_kwargs, env_wrapper / vec_env_wrapper / callback (rl-zoo3's
    `[{module.Class: kwargs}]` lists), seeds, seed (the first), eval_payloads, eval_freq, budgets.

    Parameters
    ----------
    name_or_path : str or Path
        A settings file, or a name in tuning/rl/ (ppo_lag_case1, ppo_case1, sac_lag_case1, ppo_shelf, ...).

    Returns
    -------
    dict
        The flat settings, checked (one-line errors naming the file and key).
    """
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
    for cls, kwargs in _class_specs(config["env_wrapper"]):
        if issubclass(cls, StartupSchedule):
            return kwargs
    return None


def guard_kwargs(config: dict) -> dict | None:
    """The settings of the DomainGuard the policy is evaluated through (the projection at every control
    step of the start-up): env_wrapper's (guarded training too), else eval_guard_s's, else None."""
    for cls, kwargs in _class_specs(config["env_wrapper"]):
        if issubclass(cls, DomainGuard):
            return kwargs
    return None if config.get("eval_guard_s") is None else {"guard_s": float(config["eval_guard_s"])}


def _domain_guard():
    return DomainGuard


def guarded(env: gym.Env, config: dict) -> gym.Env:
    """env inside the DomainGuard the config evaluates through, if any."""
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


def _env_id(config: dict) -> str:
    # "ppc_gym:ID" makes gym.make import ppc_gym (and register the ids) in each subprocess too
    return config["env_id"] if ":" in config["env_id"] else f"ppc_gym:{config['env_id']}"
