"""Gain scheduling through the start-up: what the RL policy sees and sets, as a gymnasium wrapper.

On Case 1 every unsafe step of a constant gain set falls in the start-up transient (the first
~0.6 s: the law leaves its domain while alpha rises, and an uncompensated payload pulls S1 past its
bound before the law has built up torque). So the policy schedules the gains during the first
`schedule_s` seconds, one decision every `decision_interval` physics steps, and then holds the gains
in effect to the end of the run (the rest of the episode is one transition: the full 10 s are
simulated and scored, but the agent spends no decisions where constant gains already suffice; the
tail runs as one step of the env's episode mode).

- **action**: a correction to the task's own gains in the env's action coordinates,
  env action = clip(base + scale * policy action, -1, 1), so the untrained policy (mean 0) starts
  from a constant gain set (`base_gains`; default the task's, the paper's).
- **observation**: the env's observation with the phase t/T set to 0 (the policy must not key on
  the episode length: it reads alpha, the errors, lambda2, speeds and the gains in effect). No payload.
- **reward**: the env's reward minus `worst_ratio_weight` times each rise of the worst |e|/w1 so far
  (the episode's sum is the final worst |e|/w1, the figure the comparison ranks).

`ScheduledPolicy` applies the same rules to a trained SB3 model so that it acts on the *plain* env
(`compare-tuners`, `ppc-gym run`-style evaluation) exactly as it did in training.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from ppc_gym.control.gain_sets import load_gain_set


@dataclass(frozen=True)
class ScheduleSettings:
    base: tuple[float, ...]  # the env's action coordinates of the task's gains (3n)
    n: int  # joints
    duration_s: float  # the reference's duration (phase t/T -> t)
    schedule_s: float | None = 1.0  # None: the policy decides through the whole run
    scale: float = 1.0
    worst_ratio_weight: float = 1.0

    def to_dict(self) -> dict:
        return {
            "base": list(self.base),
            "n": self.n,
            "duration_s": self.duration_s,
            "schedule_s": self.schedule_s,
            "scale": self.scale,
            "worst_ratio_weight": self.worst_ratio_weight,
        }

    def holding(self, obs: np.ndarray) -> bool:
        """True once the start-up schedule is over (t >= schedule_s, t read from the env's phase entry)."""
        return self.schedule_s is not None and float(obs[7 * self.n]) * self.duration_s >= self.schedule_s - 1e-9

    def policy_observation(self, obs: np.ndarray) -> np.ndarray:
        seen = np.array(obs, dtype=np.float32, copy=True)
        seen[7 * self.n] = 0.0
        return seen

    def env_action(self, obs: np.ndarray, policy_action: np.ndarray | None) -> np.ndarray:
        """The plain env's action: the held gains after the schedule, else base + scale * policy action."""
        if policy_action is None or self.holding(obs):
            return np.asarray(obs[4 * self.n : 7 * self.n], dtype=np.float64)  # the gains in effect, unchanged
        return np.clip(np.asarray(self.base) + self.scale * np.asarray(policy_action, dtype=float), -1.0, 1.0)


def schedule_settings(
    env: gym.Env,
    schedule_s: float | None = 1.0,
    scale: float = 1.0,
    worst_ratio_weight: float = 1.0,
    base_gains: str | None = None,
) -> ScheduleSettings:
    """Settings for `env`; `base_gains` names the gain set the corrections start from (a shipped set
    or a YAML file; default: the env's own initial gains, the task's)."""
    core = env.unwrapped
    if schedule_s is not None and not schedule_s > 0:
        raise ValueError(f"schedule_s must be > 0 seconds or null (schedule the whole run), got {schedule_s}")
    if not scale > 0 or worst_ratio_weight < 0:
        raise ValueError(f"scale must be > 0 and worst_ratio_weight >= 0, got {scale}, {worst_ratio_weight}")
    if base_gains is None:
        base = core.gain_space.to_action(core.initial_gains)
    else:
        values = load_gain_set(base_gains).values
        base = core.gain_space.to_action({g: values[g] for g in ("a", "c", "w2")})
    return ScheduleSettings(
        tuple(float(v) for v in base),
        core.n,
        float(core.reference.duration),
        None if schedule_s is None else float(schedule_s),
        float(scale),
        float(worst_ratio_weight),
    )


class StartupSchedule(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The PPC env as the scheduling policy trains on it (see the module's docstring). Its settings are
    recorded in `env.spec.additional_wrappers`, so that `gym.make(env.spec)` rebuilds the wrapped env."""

    def __init__(
        self,
        env: gym.Env,
        schedule_s: float | None = 1.0,
        scale: float = 1.0,
        worst_ratio_weight: float = 1.0,
        base_gains: str | None = None,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, schedule_s=schedule_s, scale=scale, worst_ratio_weight=worst_ratio_weight, base_gains=base_gains
        )
        gym.Wrapper.__init__(self, env)
        self.settings = schedule_settings(env, schedule_s, scale, worst_ratio_weight, base_gains)
        self._obs, self._worst = None, 0.0

    @property
    def max_episode_steps(self) -> int:
        """Decisions (this wrapper's steps, what a Monitor counts) in an episode that runs to the end of the
        reference: those of the schedule, up to the one after which the phase the env reports reaches
        schedule_s (as the observation holds it, in float32: the 40th on the 3 s training episodes of
        ppo_lag_case1, the 41st on its 10 s runs), whose step also holds the gains to the end; the plain
        env's count with schedule_s null."""
        core = self.env.unwrapped
        steps, interval = core.max_episode_steps, core.decision_interval
        if self.settings.schedule_s is None or core.decision == "episode":
            return steps
        duration = max(core.reference.duration, 1e-12)
        for k in range(1, steps):
            t = float(core.reference.t[min(k * interval, core._last_step)])
            if float(np.float32(t / duration)) * self.settings.duration_s >= self.settings.schedule_s - 1e-9:
                return k
        return steps

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._obs, self._worst = obs, 0.0
        return self.settings.policy_observation(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self._step(self.settings.env_action(self._obs, action))
        cost, parts = info["cost"], {k: info[k] for k in info if k.startswith("cost_")}
        if not (terminated or truncated) and self.settings.holding(obs):  # hold the gains to the end
            obs, more, terminated, truncated, info = self._hold(obs)
            reward += more
            cost += info["cost"]
            parts = {k: parts[k] + info[k] for k in parts}
        self._obs = obs
        return self.settings.policy_observation(obs), reward, terminated, truncated, {**info, "cost": cost, **parts}

    def _hold(self, obs):
        """The rest of the run with the gains in effect, as one step of the env's episode mode: the same
        physics, reward (summed over the same decision_interval) and cost as decision by decision, at a
        fraction of the cost (no per-decision projection, which held gains do not need at a decision
        boundary unless |lambda2| is already past the margin)."""
        core = self.env.unwrapped
        core.decision = "episode"
        try:
            return self._step(self.settings.env_action(obs, None))
        finally:
            core.decision = "step"

    def _step(self, env_action):
        obs, reward, terminated, truncated, info = self.env.step(env_action)
        worst = max(info["max_error_ratio"])
        reward -= self.settings.worst_ratio_weight * max(0.0, worst - self._worst)
        self._worst = max(self._worst, worst)
        return obs, reward, terminated, truncated, info


class DomainGuard(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The env's projection at every control step of the first `guard_s` seconds, not only at decisions.

    Why: in the Case 1 start-up the torque saturates and lambda2 leaves its domain within ~6 ms of
    crossing the margin (S0 at 0 kg: lambda2/w2 -0.35 -> -1.03 between t = 24 and 30 ms), faster than any
    decision of 20 ms. With the projection of the action (raise w2 / lower a just enough, docs/envs.md) re-applied
    at every control step, the hand-tuned set keeps every step inside the domain at 0-2.2 kg with gains
    in their ranges (docs/rl.md). One step of this wrapper is still one decision of the agent (the same
    action, the same reward scale and summed costs); after `guard_s` it is the plain env's step. Recorded
    in `env.spec.additional_wrappers` as StartupSchedule is.
    """

    def __init__(self, env: gym.Env, guard_s: float = 1.0):
        gym.utils.RecordConstructorArgs.__init__(self, guard_s=guard_s)
        gym.Wrapper.__init__(self, env)
        if not guard_s > 0:
            raise ValueError(f"guard_s must be > 0 seconds, got {guard_s}")
        self.guard_s = float(guard_s)

    def step(self, action):
        core = self.env.unwrapped
        interval = core.decision_interval
        t = float(core.reference.t[min(core.loop.k, core.loop.steps - 1)])
        if core.decision == "episode" or interval == 1 or t >= self.guard_s - 1e-9:
            return self.env.step(action)
        core.decision_interval = 1
        try:
            return self._substeps(action, interval, core.violation_penalty)
        finally:
            core.decision_interval = interval

    def _substeps(self, action, interval: int, penalty: float):
        reward, cost, projected, clipped = 0.0, {}, None, False
        for _ in range(interval):
            obs, r, terminated, truncated, info = self.env.step(action)
            reward += r
            for key in info:
                if key == "cost" or key.startswith("cost_"):
                    cost[key] = cost.get(key, 0.0) + info[key]
            projected = info["projected"] if projected is None else projected | info["projected"]
            clipped = clipped or info["action_clipped"]
            if terminated or truncated:
                break
        # a step of 1 control step pays its rate in full; a decision pays the mean rate, the penalty once
        ended_by_cause = terminated and info.get("terminated_by") is not None
        reward = (reward + penalty * ended_by_cause) / interval - penalty * ended_by_cause
        return obs, reward, terminated, truncated, {**info, **cost, "projected": projected, "action_clipped": clipped}


class ScheduledPolicy:
    """obs -> action of the plain env, from an SB3 model trained on StartupSchedule."""

    def __init__(self, model, settings: ScheduleSettings):
        self.model, self.settings = model, settings

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.settings.holding(obs):
            return self.settings.env_action(obs, None)
        action, _ = self.model.predict(self.settings.policy_observation(obs), deterministic=True)
        return self.settings.env_action(obs, action)
