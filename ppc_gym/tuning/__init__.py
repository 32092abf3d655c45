"""Tuning: gain sets as data, and the tuners (Optuna, RL) that search them."""
from ppc_gym.tuning.gains import (
    GainSet,
    build_controller,
    list_gain_sets,
    load_gain_set,
)

__all__ = ["GainSet", "build_controller", "list_gain_sets", "load_gain_set"]
