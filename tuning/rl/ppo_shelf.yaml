# RL tuner settings for `ppc-gym train-rl` (stable-baselines3 PPO). The agent sets a_j, c_j, w2_j of the
# proposed law every `decision_interval` physics steps; the payload changes from episode to episode.
env_id: BaxterShelfPPC-v0
env_kwargs:
  decision_interval: 100        # physics steps per decision (0.1 s)
  payload_range: [0.0, 2.2]     # kg, sampled per episode
  # Leaving the law's domain is a cost (info["cost"]), not the end of the episode: ending it made
  # exploration die out (with PPO's action noise nearly every episode ended within a few decisions).
  # The evaluation runs record any domain violation in results.json and in the outcome column.
  terminate_on_domain_violation: false
total_timesteps: 20000          # decisions; about 3 minutes on 2 cores
n_envs: 2
seed: 0
ppo:                            # keyword arguments of stable_baselines3.PPO
  n_steps: 512
  batch_size: 128
  learning_rate: 0.0003
  gamma: 0.99
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -1.5          # explore near the policy's mean: with std 1 almost every episode left the law's domain
eval_payloads: [0.0, 1.8]
