"""The Optuna tuner's old import path: everything of `ppc_gym.tuning.optuna` (the package that holds it, split
into space, objective, storage, study and report), for the code, notebooks and docs that import
`ppc_gym.tuning.optuna_tuner`. A test that patches a function where the tuner calls it patches its module in
the package (e.g. `ppc_gym.tuning.optuna.objective.run_payload`)."""

from __future__ import annotations

import sys

from ppc_gym.tuning import optuna as _package

# the old name is the package itself: every name it holds, listed once (in the package)
sys.modules[__name__] = _package
