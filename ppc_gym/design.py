"""The study's design constants, in one low module: the plant variants every result is judged on, the
training and the held-out payloads, the tuners and seeds of the comparison, its budget, and the window
[t_u, t_end] in which the physical limit judges the start-up (t_u is the law's own default). The comparison
(`ppc_gym.comparison`), the physical limit (`ppc_gym.oracle`), the tuners' evaluations (`ppc_gym.tuning`)
and the CLI's defaults all read them here."""

from __future__ import annotations

from ppc_gym.control.law import DEFAULT_T_U
from ppc_gym.plant.conditions import RandomisedPlant
from ppc_gym.plant.sim import PlantOptions

# The held-out conditions every result is evaluated on (plant variants; no tuner tunes on them unless
# --tune-variant says so). The encoder noise is of the order of a 14-bit encoder's resolution
# (2 pi / 2^14 ~ 4e-4 rad) and of its differentiated velocity; the model mismatches are +-20 % on
# every link's mass and inertia (the robot's gravity compensation still the nominal model's), twice
# the model's joint damping (0.7 N m s/rad) with 1 N m of dry friction, and three times its rotor
# inertia (armature 0.01 kg m^2).
VARIANTS = {
    "ideal": PlantOptions(),
    "delay": PlantOptions(command_delay=1),
    "delay2": PlantOptions(command_delay=2),
    "noise": PlantOptions(q_noise_std=2e-4, dq_noise_std=5e-3),
    "heavy-links": PlantOptions(link_mass_scale=1.2),
    "light-links": PlantOptions(link_mass_scale=0.8),
    "friction": PlantOptions(damping=1.4, frictionloss=1.0),
    "armature": PlantOptions(armature=0.03),
}
# What the tuners may simulate while tuning (--tune-variant): one of the plants above, or "randomised", a plant
# drawn per trial (per episode) from intervals reaching half-way towards the held-out conditions
TUNE_VARIANTS = {**VARIANTS, "randomised": RandomisedPlant()}
TRAIN_PAYLOADS = (0.0, 1.8)  # the paper's two payloads
HELD_OUT_PAYLOADS = (0.3, 0.6, 0.9, 1.2, 1.5, 2.0, 2.2)  # spread over 0-2.2 kg, none a training one
# Every search among them is scored on the judged figure (optuna-margin and optuna-rmste, scored otherwise, by name)
DEFAULT_TUNERS = ("paper", "hand", "hand-guard", "optuna", "optuna-plain", "optuna-cmaes", "rl")
DEFAULT_SEEDS = tuple(range(10))  # enough that the leading tuners' order is decided (ppc_gym.verdict)
BUDGET_SIM_S = 3000.0  # s simulated per tuner: about what the shipped RL policies trained on (median 2940 s)
T_U = DEFAULT_T_U  # s: errors are judged from here (the law's t_u) ...
T_END = 0.4  # s: ... to here, in the physical limit's start-up window (ppc_gym.oracle)
