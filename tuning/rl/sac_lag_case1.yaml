# SAC with the Lagrangian cost penalty (lambda on info["cost"], as for PPO-Lagrangian) on Case 1 under
# payloads 0-1.8 kg. rl-zoo3:
#   python -m rl_zoo3.train --algo sac --env BaxterFreeSinePPC-v0 --gym-packages ppc_gym \
#     --conf-file tuning/rl/sac_lag_case1.yaml -n 20000 --eval-freq -1
# SAC takes one gradient step per decision, so it is slower per decision than PPO on 2 cores.
BaxterFreeSinePPC-v0:
  n_envs: 2
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 100000
  batch_size: 256
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
  policy_kwargs:
    log_std_init: -1.5
    net_arch: [64, 64]
  env_kwargs:
    decision_interval: 20
    payload_choices: [0.0, 1.8]   # kg, one per episode: the training payloads, nothing between
    duration_s: 3.0
    terminate_on_domain_violation: false
    terminate_on_bound: false
  env_wrapper:
    - ppc_gym.tuning.rl_schedule.StartupSchedule:
        base_gains: ppc_hand_case1
        schedule_s: 0.8
        scale: 0.5
        worst_ratio_weight: 1.0
  vec_env_wrapper:
    - ppc_gym.tuning.lagrangian.VecCostPenalty:
        budget: 10.0
        lr: 0.005
        initial: 1.0
        update_episodes: 8
        lagrangian: true
  callback:
    - ppc_gym.tuning.lagrangian.SafetyLogger
ppc_gym:
  algo: sac
  seeds: [0, 1, 2]
  eval_payloads: [1.9, 2.1]     # held out: above the training range, none of the comparison's held-out set
  select_on: train                # best_model.zip picked on the training payloads 0 and 1.8 kg, as a constant
                                  # tuner may; 1.9/2.1 kg are only logged (the held-out curve)
  eval_guard_s: 0.8               # evaluations run through the DomainGuard for the start-up (training does not)
  eval_freq: 5000
  checkpoint_freq: 4000            # decisions between checkpoints (scored afterwards for the time-to-result curve)
  wall_budget_s: null
  sim_budget_s: 2760              # as ppo_lag_case1: with the hand set's 240 s, the comparison's 3000 s per seed
  sim_budget_counts_selection: true
