"""PPO-Lagrangian's safety machinery for any SB3 algorithm: a Lagrange multiplier lambda on the env's
safety cost (`info["cost"]`, unsafe physics steps per decision) against a cost budget per episode.

The agent maximises  (reward - lambda * cost / decision_interval) / (1 + lambda)  (the cost as the
fraction of a decision's physics steps that were unsafe), and lambda follows the episodes' costs:

    lambda <- clip(lambda + lr * (mean episode cost - budget), 0, max_value)

so it rises while the episodes cost more than the budget and falls (to 0) while they cost less, as
in the safe-RL benchmarks' PPO-Lagrangian (Ray, Achiam & Amodei 2019). `VecCostPenalty` applies the
penalty and updates lambda in the training process (a VecEnv wrapper, so it also works with
rl-zoo3's `vec_env_wrapper` and with SubprocVecEnv); `SafetyLogger` writes lambda and the costs to
the SB3 logger (TensorBoard). With `lagrangian: false` lambda stays 0: unconstrained PPO, with the
same cost bookkeeping (episodes, unsafe episodes, simulated seconds) for the comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


@dataclass
class LagrangeMultiplier:
    """lambda >= 0 of the constraint  E[episode cost] <= budget  (cost in unsafe physics steps)."""

    budget: float = 0.0
    lr: float = 0.01
    value: float = 0.0
    max_value: float = 100.0
    history: list[float] = field(default_factory=list)

    def __post_init__(self):
        if self.budget < 0 or self.lr < 0 or self.value < 0 or self.max_value <= 0:
            raise ValueError(
                f"LagrangeMultiplier needs budget >= 0, lr >= 0, value >= 0 and max_value > 0, "
                f"got budget={self.budget}, lr={self.lr}, value={self.value}, max_value={self.max_value}"
            )

    def update(self, episode_costs) -> float:
        """One dual step from the costs of the episodes that ended since the last update."""
        costs = np.asarray(episode_costs, dtype=float)
        if costs.size == 0:
            raise ValueError("LagrangeMultiplier.update needs the cost of at least one episode, got none")
        self.value = float(np.clip(self.value + self.lr * (costs.mean() - self.budget), 0.0, self.max_value))
        self.history.append(self.value)
        return self.value


class VecCostPenalty(VecEnvWrapper):
    """Reward -> (reward - lambda * cost / cost_scale) / (1 + lambda); keeps the episodes' safety record.

    cost_scale defaults to the env's decision_interval. lambda is updated after every
    `update_episodes` finished episodes (all envs together); `lagrangian=False` keeps it at 0.
    Counts: `episodes`, `unsafe_episodes` (episode cost > 0), `bound_episodes` (a bound broken after
    t_u), `sim_s` (simulated seconds of all envs),
    `episode_costs` (every finished episode's cost, in order) and `episode_bound_steps` (its physics steps
    that broke a bound after t_u), so that "unsafe" can be judged afterwards against any budget.
    """

    def __init__(
        self,
        venv: VecEnv,
        budget: float = 0.0,
        lr: float = 0.01,
        initial: float = 0.0,
        max_value: float = 100.0,
        update_episodes: int = 8,
        cost_scale: float | None = None,
        lagrangian: bool = True,
    ):
        super().__init__(venv)
        if int(update_episodes) != update_episodes or update_episodes < 1:
            raise ValueError(f"update_episodes must be a positive whole number, got {update_episodes}")
        self.multiplier = LagrangeMultiplier(
            budget=budget, lr=lr if lagrangian else 0.0, value=initial if lagrangian else 0.0, max_value=max_value
        )
        self.lagrangian, self.update_episodes = bool(lagrangian), int(update_episodes)
        self.cost_scale = float(cost_scale if cost_scale is not None else _decision_interval(venv))
        if not self.cost_scale > 0:
            raise ValueError(f"cost_scale must be > 0, got {self.cost_scale}")
        self.episodes, self.unsafe_episodes, self.bound_episodes, self.sim_s = 0, 0, 0, 0.0
        self.episode_costs: list[float] = []
        self.episode_bound_steps: list[int] = []
        self._pending: list[float] = []
        self._running_cost = np.zeros(self.num_envs)
        self._last_t = np.zeros(self.num_envs)

    def reset(self):
        self._running_cost[:] = 0.0
        self._last_t[:] = 0.0
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([float(info.get("cost", 0.0)) for info in infos])
        lam = self.multiplier.value
        # divided by 1 + lambda (as in the safe-RL benchmarks' PPO-Lagrangian) so that the return keeps
        # its scale however large lambda grows
        rewards = (rewards - lam * costs / self.cost_scale) / (1.0 + lam)
        self._running_cost += costs
        for i, info in enumerate(infos):
            t = float(info.get("t", self._last_t[i]))
            self.sim_s += max(0.0, t - self._last_t[i])
            self._last_t[i] = t
            if dones[i]:
                bound_steps = int(info.get("episode_cost_parts", {}).get("bound", 0))
                self.bound_episodes += bound_steps > 0
                self.episode_bound_steps.append(bound_steps)
                self._episode_ended(float(info.get("episode_cost", self._running_cost[i])))
                self._running_cost[i], self._last_t[i] = 0.0, 0.0
        return obs, rewards.astype(np.float32), dones, infos

    def _episode_ended(self, cost: float) -> None:
        self.episodes += 1
        self.unsafe_episodes += cost > 0
        self.episode_costs.append(cost)
        self._pending.append(cost)
        if len(self._pending) >= self.update_episodes:
            if self.lagrangian:
                self.multiplier.update(self._pending)
            self._pending = []


def _decision_interval(venv: VecEnv) -> float:
    """Physics steps per decision of the (first) env, so that cost / scale is an unsafe fraction."""
    try:
        return float(venv.get_attr("decision_interval", indices=[0])[0])
    except AttributeError:
        return 1.0


def find_cost_penalty(env) -> VecCostPenalty | None:
    """The VecCostPenalty in a chain of VecEnv wrappers, if any."""
    while env is not None:
        if isinstance(env, VecCostPenalty):
            return env
        env = getattr(env, "venv", None)
    return None


class SafetyLogger(BaseCallback):
    """Logs lambda, the recent episodes' mean cost, unsafe episodes and simulated seconds (safety/*)."""

    def _on_step(self) -> bool:
        penalty = find_cost_penalty(self.training_env)
        if penalty is None:
            raise ValueError(
                "SafetyLogger needs the training env wrapped in VecCostPenalty "
                "(ppc_gym.tuning.lagrangian.VecCostPenalty)"
            )
        self.logger.record("safety/lagrange_multiplier", penalty.multiplier.value)
        self.logger.record("safety/unsafe_episodes", penalty.unsafe_episodes)
        self.logger.record("safety/episodes", penalty.episodes)
        self.logger.record("safety/sim_s", penalty.sim_s)
        if penalty.episode_costs:
            self.logger.record("safety/episode_cost_mean", float(np.mean(penalty.episode_costs[-20:])))
        return True
