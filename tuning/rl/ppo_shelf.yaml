# RL tuner settings for `ppc-gym train-rl --config ppo_shelf` (stable-baselines3 PPO), in rl-baselines3-zoo's
# hyperparameter format. The agent sets a_j, c_j, w2_j of the proposed law every `decision_interval`
# physics steps; the payload changes from episode to episode.
BaxterShelfPPC-v0:
  n_envs: 2
  n_timesteps: 20000            # decisions; about 3 minutes on 2 cores
  policy: MlpPolicy
  n_steps: 512
  batch_size: 128
  learning_rate: 0.0003
  gamma: 0.99
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -1.5          # explore near the policy's mean: with std 1 almost every episode left the law's domain
  env_kwargs:
    decision_interval: 100      # physics steps per decision (0.1 s)
    payload_range: [0.0, 2.2]   # kg, sampled per episode
    # Leaving the law's domain is counted as a cost (info["cost"]), not the end of the episode: ending it
    # made exploration die out (with PPO's action noise nearly every episode ended within a few decisions).
    terminate_on_domain_violation: false
ppc_gym:
  algo: ppo
  seeds: [0]
  eval_payloads: []             # this run trains on every payload up to 2.2 kg: nothing is held out
