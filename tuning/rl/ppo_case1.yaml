# Unconstrained PPO (the same settings with lambda held at 0) gain scheduling on Case 1 (free-space sinusoids) on the training payloads 0 and 1.8 kg.
# The block named by the env id is rl-baselines3-zoo's hyperparameter format: rl-zoo3 trains with it as is,
#   python -m rl_zoo3.train --algo ppo --env BaxterFreeSinePPC-v0 --gym-packages ppc_gym \
#     --conf-file tuning/rl/ppo_case1.yaml --vec-env subproc -n 100000 --eval-freq 8000 --eval-episodes 1 \
#     --n-eval-envs 1 --eval-env-kwargs decision_interval:20 payload_kg:2.1 terminate_on_bound:False \
#     terminate_on_domain_violation:False
# (checked with rl_zoo3 2.9.2 and -n 1024: trains, evaluates at the held-out 2.1 kg, saves best_model.zip;
# its eval reward includes the Lagrangian penalty, as VecCostPenalty wraps its eval env too)
# `ppc-gym train-rl --config ppo_case1` reads the same block plus the `ppc_gym:` block below
# (rl-zoo3 ignores it): algorithm, seeds, held-out evaluation payloads and budgets.
BaxterFreeSinePPC-v0:
  n_envs: 2                       # SubprocVecEnv, one env per core
  n_timesteps: !!float 2e5        # decisions; the wall-clock budget below usually ends training first
  policy: MlpPolicy
  n_steps: 256                    # per env: 512 decisions (about 13 training episodes) per update
  batch_size: 128
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    log_std_init: -1.2            # explore near the mean (the base gains): std 1 leaves the domain at once
    net_arch: [64, 64]
  env_kwargs:
    decision_interval: 20         # physics steps per decision (20 ms): the start-up transient lasts ~0.6 s
    payload_choices: [0.0, 1.8]   # kg, one per episode: the training payloads, nothing between
    duration_s: 3.0               # training episodes: the start-up and 2.2 s after the schedule (evaluation: all 10 s)
    terminate_on_domain_violation: false   # unsafe steps are the Lagrangian's cost, not the end of the episode
    terminate_on_bound: false
  env_wrapper:
    - ppc_gym.tuning.rl_schedule.StartupSchedule:
        base_gains: ppc_hand_case1  # corrections start from the hand-tuned set (its 24 runs are part of the cost)
        schedule_s: 0.8           # the policy decides for 0.8 s, then the gains in effect are held
        scale: 0.5                # action = the base gains + scale * policy output (action coordinates)
        worst_ratio_weight: 1.0   # reward also pays for the episode's worst |e|/w1
  vec_env_wrapper:
    - ppc_gym.tuning.lagrangian.VecCostPenalty:
        budget: 10.0              # unsafe physics steps per episode allowed on average
        lr: 0.005                 # lambda += lr * (mean episode cost - budget) every 8 episodes
        initial: 1.0
        update_episodes: 8
        lagrangian: false         # unconstrained: lambda stays 0, costs are only counted
  callback:
    - ppc_gym.tuning.lagrangian.SafetyLogger
ppc_gym:
  algo: ppo
  seeds: [0, 1, 2]
  # held-out payloads of the EvalCallback: outside the training range (above 1.8 kg) and none of the
  # comparison's held-out set (0.3 ... 2.2 kg), so picking the best model does not look at the final test
  eval_payloads: [1.9, 2.1]
  select_on: train                # best_model.zip picked on the training payloads 0 and 1.8 kg, as a constant
                                  # tuner may; 1.9/2.1 kg are only logged (the held-out curve)
  eval_guard_s: 0.8               # evaluations run through the DomainGuard for the start-up (training does not)
  eval_freq: 8000                 # decisions between evaluations
  checkpoint_freq: 4000            # decisions between checkpoints (scored afterwards for the time-to-result curve)
  wall_budget_s: null
  sim_budget_s: 2760              # as ppo_lag_case1: with the hand set's 240 s, the comparison's 3000 s per seed
  sim_budget_counts_selection: true
