"""The plant's held-out conditions (PlantOptions): a command delay of several periods, model mismatch
in the links' masses with the robot's nominal gravity compensation, joint friction."""

import numpy as np
import pytest

from ppc_gym.experiment import make_plant
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.tasks import load_task


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_a_command_reaches_the_arm_delay_periods_late(delay):
    plant = make_plant(load_task("case1"), PlantOptions(command_delay=delay))
    plant.reset(np.zeros(plant.n))
    commands = [np.full(plant.n, float(k + 1)) for k in range(delay + 3)]
    applied = [plant.step(tau).copy() for tau in commands]
    for k, tau in enumerate(applied):
        np.testing.assert_array_equal(tau, 0.0 if k < delay else commands[k - delay])


def test_heavier_links_keep_the_nominal_gravity_compensation():
    """x1.2 on every link: masses and inertias scale, the compensating force is the nominal model's, so
    the arm held by zero torque starts to sag (with x1.0 it stays)."""
    task = load_task("case1")
    nominal, heavy = (make_plant(task, PlantOptions(link_mass_scale=s)) for s in (1.0, 1.2))
    arm = heavy.model.body_gravcomp > 0
    np.testing.assert_allclose(heavy.model.body_mass[arm], 1.2 * nominal.model.body_mass[arm])
    np.testing.assert_allclose(heavy.model.body_inertia[arm], 1.2 * nominal.model.body_inertia[arm])
    np.testing.assert_allclose(
        heavy.model.body_mass * heavy.model.body_gravcomp, nominal.model.body_mass * nominal.model.body_gravcomp
    )
    drift = {}
    for name, plant in (("nominal", nominal), ("heavy", heavy)):
        plant.reset(task.reference(plant.dt).q[0])
        q0 = plant.data.qpos[plant.qpos_adr].copy()
        for _ in range(200):
            plant.step(np.zeros(plant.n))
        drift[name] = np.abs(plant.data.qpos[plant.qpos_adr] - q0).max()
    assert drift["nominal"] < 1e-6 < 1e-3 < drift["heavy"]


def test_friction_options_set_the_controlled_joints_only():
    """Three of the seven joints controlled: those get the options, the other four keep the model's."""
    from ppc_gym.plant.sim import Plant

    task = load_task("case2")
    nominal = Plant(task.model, joints=task.joints[:3])
    plant = Plant(task.model, joints=task.joints[:3], options=PlantOptions(damping=1.4, frictionloss=1.0))
    np.testing.assert_array_equal(plant.model.dof_damping[plant.dof_adr], 1.4)
    np.testing.assert_array_equal(plant.model.dof_frictionloss[plant.dof_adr], 1.0)
    others = np.setdiff1d(np.arange(plant.model.nv), plant.dof_adr)
    assert others.size == 4
    np.testing.assert_array_equal(plant.model.dof_damping[others], nominal.model.dof_damping[others])
    np.testing.assert_array_equal(plant.model.dof_frictionloss[others], nominal.model.dof_frictionloss[others])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"command_delay": 1.5}, "command_delay"),
        ({"command_delay": -1}, "command_delay"),
        ({"link_mass_scale": 0.0}, "link_mass_scale"),
        ({"damping": -1.0}, "damping"),
        ({"frictionloss": float("nan")}, "frictionloss"),
    ],
)
def test_bad_conditions_are_refused_naming_the_option(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PlantOptions(**kwargs)


def test_true_is_the_one_step_delay_of_earlier_records():
    assert PlantOptions(command_delay=True) == PlantOptions(command_delay=1)
    assert PlantOptions(command_delay=True).command_delay == 1


def test_a_randomised_plant_draws_by_its_seed_alone_inside_its_intervals():
    from ppc_gym.plant.conditions import RandomisedPlant

    plants = RandomisedPlant()
    draws = [plants.draw(3, k) for k in range(40)]
    assert draws == [plants.draw(3, k) for k in range(40)]  # the seed words decide, nothing else
    assert len(set(draws)) == 40 and {d.command_delay for d in draws} == {0, 1}
    assert all(0.9 <= d.link_mass_scale <= 1.1 and 0.0 <= d.frictionloss <= 0.5 for d in draws)
    assert RandomisedPlant.from_record(plants.record()) == plants
    with pytest.raises(ValueError, match=r"link_mass_scale must be an interval .* given|link_mass_scale.*got"):
        RandomisedPlant(link_mass_scale=(1.2, 0.8))
    with pytest.raises(ValueError, match="command_delay must list whole numbers"):
        RandomisedPlant(command_delay=(0, 99))


def test_a_search_on_the_randomised_plant_scores_each_trial_on_its_own_draw():
    """--tune-variant randomised: the trial's plant is RandomisedPlant.draw(seed, trial number), the same for
    each of its payloads, so the paper's trial (trial 0) scores what a run on that draw gives."""
    from ppc_gym.plant.conditions import RandomisedPlant
    from ppc_gym.tuning.optuna_tuner import load_search_space, run_payload, search

    task, plants = load_task("case1"), RandomisedPlant()
    study, _ = search(
        task,
        load_search_space("ppc_default", task),
        n_trials=3,
        payloads=[1.8],
        plant_options=plants,
        seed=5,
        prune=False,
    )
    paper = study.trials[0]
    assert paper.user_attrs["paper"]
    from ppc_gym.control.gain_sets import load_gain_set

    drawn = plants.draw(5, paper.number)
    results, _, _ = run_payload(task, load_gain_set("ppc_paper_case1"), 1.8, drawn)
    ideal, _, _ = run_payload(task, load_gain_set("ppc_paper_case1"), 1.8, PlantOptions())
    assert paper.user_attrs["worst_error_ratio"] == max(results["max_error_ratio"])
    assert paper.user_attrs["worst_error_ratio"] != max(ideal["max_error_ratio"])
