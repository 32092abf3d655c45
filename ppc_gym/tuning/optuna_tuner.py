"""The Optuna tuner's old import path: everything of `ppc_gym.tuning.optuna` (the package that holds it, split
into space, objective, storage, study and report), for the code, notebooks and docs that import
`ppc_gym.tuning.optuna_tuner`. A test that patches a function where the tuner calls it patches its module in
the package (e.g. `ppc_gym.tuning.optuna.objective.run_payload`)."""

from __future__ import annotations

from ppc_gym.tuning.optuna.space import (  # noqa: F401
    GainRange,
    OBJECTIVES,
    PPC_KEYS,
    SearchSpace,
    _check_payloads,
    _low_high,
    gains_from_params,
    load_search_space,
    paper_params,
)
from ppc_gym.tuning.optuna.objective import (  # noqa: F401
    Budget,
    Objective,
    OverBudget,
    PAPER_ATTR,
    SKIP_CLEARANCE,
    _trials,
    best_trial,
    is_feasible,
    paper_trial,
    rank,
    run_payload,
    safety_tier,
    score,
    spent_sim_s,
)
from ppc_gym.tuning.optuna.storage import (  # noqa: F401
    DEFAULT_HEARTBEAT_S,
    MAX_RETRY,
    RECONNECT_RETRIES,
    SCHEMA_RETRIES,
    _SCHEMA_RACES,
    _made_meanwhile,
    _retry_callback,
    _schema_lock,
    _sqlite_file,
    open_storage,
)
from ppc_gym.tuning.optuna.study import (  # noqa: F401
    SAMPLERS,
    SETTINGS_ATTR,
    _cmaes_with_pruned_copies_kept,
    _connection_lost,
    _ctrl_c_inside_trials,
    _enqueue_paper_once,
    _settings,
    _work,
    _work_until_done,
    best_gains,
    finished_last,
    join,
    make_sampler,
    open_study,
    run_workers,
    search,
    study_settings,
    worker_seed,
)
from ppc_gym.tuning.optuna.report import (  # noqa: F401
    save_gain_set,
    trial_counts,
    tuning_curve,
)
