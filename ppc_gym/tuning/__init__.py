"""Tuning: the tuners (hand, Optuna, RL) that search the gains of the gain sets in
ppc_gym.control.gain_sets, and their registry (tuners.py)."""
