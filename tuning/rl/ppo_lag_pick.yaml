# PPO-Lagrangian gain scheduling on the pick-and-place task (docs/pick.md): the payload is grasped and
# released mid-motion, so the policy corrects the hand-tuned shelf set at every 50 ms decision of the round
# trip from the errors it sees (neither the mass nor the moments are in its observation). No policy is
# shipped: `ppc-gym compare-tuners pick --tuners ...,rl-train` trains one per seed within the comparison's
# budget on the training masses (and their moments) only, on the plant the comparison tunes on
# (--tune-variant). `ppc-gym train-rl --config ppo_lag_pick` reads this file too.
BaxterShelfPickPPC-v0:
  n_envs: 2                       # SubprocVecEnv, one env per core
  n_timesteps: !!float 2e5        # decisions; the simulated-seconds budget below ends training first
  policy: MlpPolicy
  n_steps: 256                    # per env: 512 decisions (about 2 training episodes) per update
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
    decision_interval: 50         # physics steps per decision (50 ms): 228 decisions per 11.4 s round trip
    payload_choices: [0.0, 1.8]   # kg, one per episode: the training payloads, nothing between
    terminate_on_domain_violation: false   # unsafe steps are the Lagrangian's cost, not the end of the episode
    terminate_on_bound: false
  env_wrapper:
    - ppc_gym.tuning.rl_schedule.StartupSchedule:
        base_gains: ppc_hand_case2  # corrections start from the hand-tuned shelf set
        schedule_s: null          # the load comes and goes mid-run: the policy decides throughout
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
  eval_guard_s: 12.0              # evaluations run through the DomainGuard for the whole run (11.4 s)
  eval_freq: 4000
  checkpoint_freq: 50000
  wall_budget_s: null
  sim_budget_s: 2760              # as ppo_lag_case1; rl-train sets the comparison's budget less the hand set's cost
  sim_budget_counts_selection: true  # the evaluations on the training payloads that pick the model count too
