"""The shipped policies (tuning/rl/policies/): which settings are shipped for which task and plant, a shipped
policy with the env it acts on as the leaderboard ran it, shipping a trained seed, and exporting for rl-zoo3."""

from __future__ import annotations

import functools
import inspect
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml

from ppc_gym.atomic import write_text
from ppc_gym.data import data_dir
from ppc_gym.plant.conditions import RandomisedPlant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tuning.rl.envs import _evaluation_kwargs, evaluation_env, policy_for, run_episode, score_payloads
from ppc_gym.tuning.rl.settings import (
    PAYLOAD_KWARGS,
    env_kwargs_from_file,
    guard_kwargs,
    load_rl_config,
    schedule_kwargs,
)
from ppc_gym.tuning.rl.training import _algorithm, _json_value
from ppc_gym.tuning.rl_schedule import DomainGuard, StartupSchedule

# (task name, plant variant tuned on) -> settings whose policies are shipped in tuning/rl/policies/
SHIPPED = {("case1", "ideal"): "ppo_lag_case1", ("case2", "delay"): "ppo_lag_shelf_delay"}


def plant_variant(options) -> str:
    """'ideal', 'delay' (the one-step command delay) or 'custom', for PlantOptions or their record."""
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
    (training command, seed, payload range, simulated seconds, episodes, unsafe episodes).

    Parameters
    ----------
    name : str
        The settings it was trained with: ppo_lag_case1, ppo_lag_shelf_delay.
    seed : int
        Its training seed.
    """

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
        `overrides` are gym.make kwargs; an env the policy was not trained for is refused (check_env).

        Parameters
        ----------
        payload_kg : float
            The payload of the run, kg.
        plant_options : PlantOptions, optional
            The plant (default: the one it was trained on).
        record_trace : bool
            Keep the run's trace (`env.unwrapped.trace()`).
        **overrides
            More gym.make keyword arguments.

        Returns
        -------
        gymnasium.Env
            The wrapped env.

        Raises
        ------
        ValueError
            An env the policy was not trained for, naming the difference.
        """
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
        """The deterministic action for an observation of the env from make_env (or one check_env accepts).

        Parameters
        ----------
        obs : array_like
            An observation of that env.

        Returns
        -------
        ndarray
            The action (the gains' correction in [-1, 1]).

        Raises
        ------
        ValueError
            An observation of another shape, or of an env without the policy's StartupSchedule.
        """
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
    kwargs = guard_kwargs(config)
    return None if kwargs is None else functools.partial(DomainGuard, **kwargs)


def progress_of(record: dict) -> list[tuple[float, float]]:
    """(simulated seconds so far, best worst |e|/w1 on the training payloads so far: no held-out payload
    enters it); the seconds of the evaluations that pick the model (on training payloads) count."""
    best, progress = float("inf"), []
    for row in record["curve"]:
        if "train_worst_error_ratio" in row:
            best = min(best, row["train_worst_error_ratio"])
        progress.append((row["train_sim_s"] + row["selection_sim_s"], best))
    return progress
