"""Tuning: gain sets as data, and the tuners (Optuna, RL) that search them."""
from ppc_gym.control.gain_sets import (
    GainSet,
    build_controller,
    list_gain_sets,
    load_gain_set,
)

__all__ = ["GainSet", "build_controller", "list_gain_sets", "load_gain_set"]
