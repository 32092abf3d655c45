"""Black-box tuning of the proposed law's gains with Optuna: in memory, in an embedded SQLite file, or
by many workers on one PostgreSQL study.

Score of a gain set (lower is better), the worst over the payloads:
    mean_j RMSTE_j / w1_j  +  penalty * (max(0, max_j max|e_j|/w1_j - 1) + halted)
Safety is also a constraint, which TPE uses (`Trial.set_constraint`, which replaced the sampler's
`constraints_func` in Optuna 5): a trial is feasible when max |e|/w1 after t_u stayed below the space's
`target_error_ratio` (default 1, the bound itself; less keeps a margin for payloads the search never
ran) and the law never left its domain, in every payload run. CMA-ES has no constraints in Optuna, so
there safety is a penalty only: the fraction of steps outside the domain joins the penalised excess.
(The domain's constraint is that fraction, not how far lambda went past w: past the edge the clipped
tan makes lambda2 jump by thousands of w2, and that swamped the bound's constraint, TPE ranking
infeasible trials by the sum.) The gains returned are the best feasible trial's, else see `best_trial`.

Pruning is exact: the score is a max over payloads and the safety tier (feasible; bounds held but
domain left; bound broken) only worsens, so neither improves as more payloads are run; once a trial's
(tier, score) so far is worse than the best completed trial's, it cannot become the best.

The budget (trials and/or simulated seconds) is the study's, shared by every worker that joins it.
The package's modules, in that order (each imports only those before it): `space` (the search space),
`objective` (a trial's score, pruning, the budget), `storage` (SQLite, journal files, PostgreSQL), `study`
(samplers, searching, workers), `report` (the gain set's file, the tuning curve). Every name is importable
from `ppc_gym.tuning.optuna` (and, as before, from `ppc_gym.tuning.optuna_tuner`).
"""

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
