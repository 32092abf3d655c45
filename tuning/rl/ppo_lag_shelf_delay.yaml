# PPO-Lagrangian gain scheduling on the shelf task (Cases 2 and 3) with the one-step command delay, under
# payloads 0-1.8 kg: the plant on which the hand-tuned shelf gains chatter at S1's torque limit and leave
# the law's domain (313 physics steps at 1.8 kg). The policy corrects the hand-tuned shelf set through the
# whole run; it is evaluated through the DomainGuard (the projection at every control step, which alone keeps
# the hand set inside the law's domain on this plant), trained without it (4x cheaper).
# `ppc-gym train-rl --config ppo_lag_shelf_delay` reads this file; the shipped policy
# (tuning/rl/policies/ppo_lag_shelf_delay_seed0.*) is what `ppc-gym compare-tuners case2 --tune-variant
# delay` runs as its "rl" tuner. rl-zoo3 reads the BaxterShelfPPC-v0 block too, but cannot pass
# plant_options (a PlantOptions object) through gym.make's keyword arguments from YAML.
BaxterShelfPPC-v0:
  n_envs: 2                       # SubprocVecEnv, one env per core
  n_timesteps: !!float 2e5        # decisions; the simulated-seconds budget below ends training first
  policy: MlpPolicy
  n_steps: 256                    # per env: 512 decisions (about 4 training episodes) per update
  batch_size: 128
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -1.2            # explore near the mean (the base gains)
    net_arch: [64, 64]
  env_kwargs:
    decision_interval: 50         # physics steps per decision (50 ms): 123 decisions per 6.1 s run
    payload_choices: [0.0, 1.8]   # kg, one per episode: the training payloads, nothing between
    plant_options: {command_delay: true}   # each torque applied one 1 ms step late
    terminate_on_domain_violation: false   # unsafe steps are the Lagrangian's cost, not the end of the episode
    terminate_on_bound: false
  env_wrapper:
    - ppc_gym.tuning.rl_schedule.StartupSchedule:
        base_gains: ppc_hand_case2  # corrections start from the hand-tuned shelf set
        schedule_s: null          # the chatter lasts the whole run: the policy decides throughout
        scale: 0.5
        worst_ratio_weight: 1.0
  vec_env_wrapper:
    - ppc_gym.tuning.lagrangian.VecCostPenalty:
        budget: 10.0              # unsafe physics steps per episode allowed on average
        lr: 0.005
        initial: 1.0
        update_episodes: 8
        lagrangian: true
  callback:
    - ppc_gym.tuning.lagrangian.SafetyLogger
ppc_gym:
  algo: ppo
  seeds: [0]
  eval_payloads: [1.9, 2.1]       # logged as the held-out curve; none of the comparison's held-out set
  select_on: train                # best_model.zip picked on the training payloads 0 and 1.8 kg (fair to the constant tuners)
  eval_guard_s: 10.0              # evaluations run through the DomainGuard for the whole run (6.1 s)
  eval_freq: 4000
  checkpoint_freq: 50000
  wall_budget_s: null
  sim_budget_s: 1500              # simulated seconds of training episodes: reproducible (same seed, same policy)
  sim_budget_counts_selection: true  # the evaluations on the training payloads that pick the model count too
