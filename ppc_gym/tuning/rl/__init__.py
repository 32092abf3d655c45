"""RL tuner: PPO(-Lagrangian) or SAC (stable-baselines3) learns to set the PPC gains a_j, c_j, w2_j while
the arm tracks.

Reads top to bottom: settings (rl-baselines3-zoo's hyperparameter format) -> vectorised envs ->
callbacks (held-out evaluation with best-model saving, budgets) -> training of one seed and of
several seeds -> learning curves -> evaluation run folders in the one result format -> the shipped
policies and the two tuners of `ppc-gym compare-tuners` ("rl": a shipped policy, "rl-train": train
within the comparison's budget).

A settings file holds one block named by the env id, read by rl-zoo3 as well
(`python -m rl_zoo3.train --algo ppo --env BaxterFreeSinePPC-v0 --gym-packages ppc_gym --conf-file
tuning/rl/ppo_lag_case1.yaml`), and a `ppc_gym:` block with what rl-zoo3 does not know (algorithm,
seeds, held-out evaluation payloads, budgets).

The package's modules, in that order (each imports only those before it): `settings`, `envs`, `training`,
`evaluation`, `shipping`, `tuners`. Every name stays importable from `ppc_gym.tuning.rl` itself.
"""

from __future__ import annotations

try:  # here rather than at each use, so that a missing extra is one clear line before any work
    import stable_baselines3  # noqa: F401
except ImportError:  # pragma: no cover - depends on the install
    raise ImportError("RL training and the RL tuners need stable-baselines3: pip install 'ppc_gym[rl]'") from None

from ppc_gym.tuning.rl.settings import (  # noqa: F401
    ALGORITHMS,
    PAYLOAD_KWARGS,
    PPCGymSettings,
    SELECT_ON,
    ZOO_KEYS,
    ZooBlock,
    _RLFileBlocks,
    _class_specs,
    _domain_guard,
    _env_id,
    check_held_out,
    env_kwargs_from_file,
    env_kwargs_to_file,
    guard_kwargs,
    guarded,
    load_rl_config,
    schedule_kwargs,
    training_payload_choices,
    training_payload_range,
)
from ppc_gym.tuning.rl.envs import (  # noqa: F401
    _evaluation_kwargs,
    _wrap,
    evaluation_env,
    make_vec_env,
    policy_for,
    run_episode,
    score_payloads,
)
from ppc_gym.tuning.rl.training import (  # noqa: F401
    _algorithm,
    _callbacks,
    _json_value,
    _sim_reserve,
    _spread,
    episode_log,
    learning_curve,
    train,
    train_seeds,
)
from ppc_gym.tuning.rl.evaluation import (  # noqa: F401
    evaluate,
    evaluate_seeds,
)
from ppc_gym.tuning.rl.shipping import (  # noqa: F401
    SHIPPED,
    ShippedPolicy,
    UNTERMINATED,
    _guard_of,
    _policy_env_kwargs,
    _settings_of,
    _wrapper_differences,
    export_rl_zoo3,
    load_policy,
    plant_variant,
    policies_dir,
    progress_of,
    ship_policy,
    shipped_name,
)
from ppc_gym.tuning.rl.tuners import (  # noqa: F401
    ShippedRL,
    TrainRL,
    _check_task,
    _with_base_cost,
    base_cost,
)
