"""Pick and place (ppc_gym.planning.pick): the round trip, the moments, the payload changing mid-run."""

import json
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from ppc_gym import compiled
from ppc_gym.control.gain_sets import build_controller, load_gain_set
from ppc_gym.experiment import make_plant, resolve_gains, run
from ppc_gym.planning.pick import GRASP_STRIDE, PickSettings, moments
from ppc_gym.planning.trajectory import from_arrays
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.rollout import ClosedLoop
from ppc_gym.tasks import load_task, task_from_dict

TRAIN, HELD_OUT = (0.0, 1.8), (0.3, 0.9, 1.2, 2.0, 2.2)


@pytest.fixture(scope="module")
def task():
    return load_task("pick")


def test_round_trip_goes_back_through_the_outbound_configurations(task):
    trip = task.resolve(1e-3).trip
    shelf = load_task("case2").reference(1e-3)
    ref = trip.reference
    out_end = int(round(trip.out[1] / 1e-3))
    assert np.array_equal(ref.q[: shelf.steps], shelf.q)  # out: the shelf task's reference as it is
    back = ref.q[shelf.steps : shelf.steps + out_end]
    assert np.array_equal(back, shelf.q[:out_end][::-1])  # back: the same rows, reversed
    assert np.array_equal(ref.q[-1], shelf.q[0]) and not ref.dq[-1].any()  # at rest at the start
    assert np.array_equal(task.w1(1e-3), load_task("case2").w1(1e-3))  # the shelf path's certified bounds
    assert ref.duration == pytest.approx(shelf.duration + trip.out[1] + task.pick.hold_s, abs=2e-3)


def test_moments_lie_in_their_windows_and_held_out_masses_get_moments_of_their_own(task):
    trip = task.resolve(1e-3).trip
    picks = {m: task.pick_of(m) for m in TRAIN + HELD_OUT}
    (g_low, g_high), (r_low, r_high) = task.pick.grasp_window, task.pick.release_window
    out_s, back_s = trip.out[1] - trip.out[0], trip.back[1] - trip.back[0]
    for p in picks.values():
        assert g_low * out_s - 1e-12 <= p.grasp_s - trip.out[0] <= g_high * out_s + 1e-12
        assert r_low * back_s - 1e-12 <= p.release_s - trip.back[0] <= r_high * back_s + 1e-12
        assert p.grasp_s < trip.out[1] <= trip.back[0] <= p.release_s  # out loaded, back empty
    trained = {round(picks[m].grasp_s, 9) for m in TRAIN}
    assert not trained & {round(picks[m].grasp_s, 9) for m in HELD_OUT}
    share = (1800 * GRASP_STRIDE) % 1.0  # the rule, once by hand
    assert picks[1.8].grasp_s == pytest.approx(trip.out[0] + (g_low + share * (g_high - g_low)) * out_s)
    assert moments(task.pick, trip, 1.8) == picks[1.8]


def _loop(task, compiled_loop, options=None, seconds=2.5):
    plant = make_plant(task, options, 0)
    full = task.reference(plant.dt)
    steps = int(round(seconds / plant.dt)) + 1
    reference = from_arrays(full.t[:steps], full.q[:steps], plant.dt)
    law = build_controller(resolve_gains(task, "ppc"), plant.n, task.w1(plant.dt), plant.dt, plant.effort_limit)
    return ClosedLoop(plant, law, reference, compiled=compiled_loop)


@pytest.mark.skipif(not compiled.available(), reason="numba or the mjData layout probe unavailable")
@pytest.mark.parametrize("options", [None, PlantOptions(command_delay=1)])
def test_compiled_loop_equals_python_loop_bit_for_bit_across_grasp_and_release(task, options):
    changes = ((700, 2.2), (1900, 0.0))
    traces = []
    for compiled_loop in (False, True):
        loop = _loop(task, compiled_loop, options)
        loop.reset(seed=2, payload_steps=changes)
        loop.run()
        traces.append(loop.arrays())
    for key in traces[0]:
        assert np.array_equal(traces[0][key], traces[1][key]), key
    # chunks that end anywhere (before, on and after a change) give the same trace too
    loop = _loop(task, True, options)
    loop.reset(seed=2, payload_steps=changes)
    while not loop.done:
        loop.run(333)
    for key, value in loop.arrays().items():
        assert np.array_equal(value, traces[0][key]), key


def test_the_payload_arrives_at_its_step_and_not_before(task):
    loop = _loop(task, None)
    loop.reset(payload_kg=0.0, payload_steps=((800, 2.2),))
    loop.run()
    loaded = loop.arrays()
    loop.reset(payload_kg=0.0)
    loop.run()
    empty = loop.arrays()
    assert np.array_equal(loaded["q"][:801], empty["q"][:801])  # the step's command moves the arm first at 801
    assert not np.array_equal(loaded["q"][801:], empty["q"][801:])
    sag = np.abs(loaded["q"][850:] - empty["q"][850:]).max()
    assert sag > 1e-5  # the unknown load pulls the arm away from the empty run's path
    # a grasp at step 0 is the payload carried from the start
    loop.reset(payload_kg=0.0, payload_steps=((0, 2.2),))
    loop.run()
    grasped = loop.arrays()
    loop.reset(payload_kg=2.2)
    loop.run()
    assert np.array_equal(grasped["q"], loop.arrays()["q"])
    assert loop.plant.payload_kg == 2.2


def test_a_pick_run_records_its_moments_and_is_the_same_with_the_same_seed(task):
    short = task  # whole round trip, 11.4 s simulated: under a second compiled
    a, trace_a = run(short, load_gain_set("ppc_paper_case2"), payload_kg=2.2, seed=4)
    b, trace_b = run(short, load_gain_set("ppc_paper_case2"), payload_kg=2.2, seed=4)
    assert a["pick"] == task.pick_of(2.2).summary() and a["payload_kg"] == 2.2
    assert np.array_equal(trace_a.q, trace_b.q)
    assert trace_a.extra["payload_steps"] == [list(c) for c in task.pick_of(2.2).payload_steps(1e-3)]


def _env_episode(gains, fast: bool):
    env = gym.make(
        "BaxterShelfPickPPC-v0", payload_kg=2.0, duration_s=3.0, terminate_on_bound=False,
        terminate_on_domain_violation=False, record_trace=True,
    )  # fmt: skip
    core = env.unwrapped
    core.fast = fast and core.fast
    action = core.gains_to_action(gains.values["a"], gains.values["c"], gains.values["w2"])
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    env.close()
    return core, info


def test_env_episode_runs_the_pick_of_experiment_run(task):
    """The env (its fused compiled path where no change falls in a decision, the three parts where one
    does) gives the trace of its plain path bit for bit, and that of experiment.run with the same gains (to
    the rounding of the gains' round trip through the action, 1e-14; the grasp moves the arm by 1e-4)."""
    gains = load_gain_set("ppc_paper_case2")
    results, trace = run(task, gains, payload_kg=2.0, seed=0)
    assert results["pick"]["grasp_s"] < 3.0  # the grasp happens within the episode, the release later
    fused, info = _env_episode(gains, True)
    plain, _ = _env_episode(gains, False)
    assert info["payload_kg"] == 2.0 and fused.plant.payload_kg == 2.0  # the mass grasped, still held
    q = fused.trace().q
    assert np.array_equal(q, plain.trace().q)
    assert np.abs(q - trace.q[: len(q)]).max() < 1e-12


def test_bad_payload_steps_and_pick_blocks_are_refused_in_one_line(task):
    loop = _loop(task, None, seconds=0.2)
    with pytest.raises(ValueError, match=r"payload_steps must be whole steps >= 0 in increasing order, got steps"):
        loop.reset(payload_steps=((50, 1.0), (10, 0.0)))
    with pytest.raises(ValueError, match=r"payload_steps masses must be finite kg >= 0, got \[1.0, -2.0\]"):
        loop.reset(payload_steps=((5, 1.0), (9, -2.0)))
    with pytest.raises(ValueError, match=r"payload_steps must be \(control step, mass kg\) pairs, got"):
        loop.reset(payload_steps=(5,))
    with pytest.raises(ValueError, match="grasp_window must be"):
        PickSettings.from_dict({"grasp_window": [0.6, 0.2]})
    raw = {
        "id": "X-v0", "model": "baxter_right_arm.xml", "joints": ["right_s0"], "duration_s": 1.0,
        "reference": {"kind": "sinusoid", "amplitude": 0.1, "period_s": 1.0, "offset": 0.0}, "w1": [0.1],
        "pick": {},
    }  # fmt: skip
    with pytest.raises(ValueError, match=r"X: key 'pick': expected no pick block \(a pick needs reference kind"):
        task_from_dict(raw, "X")


def test_load_step_limit_is_replayed_and_the_delay_costs_what_the_old_commands_miss(task):
    pytest.importorskip("casadi")
    from ppc_gym.oracle_pick import load_step_limit

    ideal = load_step_limit(task, 2.2, "grasp", PlantOptions(), window_s=0.04)
    delayed = load_step_limit(task, 2.2, "grasp", PlantOptions(command_delay=1), window_s=0.04)
    for limit in (ideal, delayed):
        assert limit["converged"]
        assert limit["upper"] == pytest.approx(limit["solver_value"], abs=1e-7)  # the replay runs the optimum
        assert limit["step_s"] == pytest.approx(task.pick_of(2.2).grasp_s, abs=1e-3)
    assert ideal["upper"] < 1e-6  # the undelayed arm can take the load at once: on the reference throughout
    # with the delay, the command under way held the arm at 0 kg: 2.2 kg at the hand pulls it off for a step
    assert 1e-5 < delayed["upper"] < 0.05
    with pytest.raises(ValueError, match="event must be one of"):
        load_step_limit(task, 2.2, "drop")


def test_limit_rows_of_a_pick_become_the_leaderboards_limit_row(tmp_path, monkeypatch):
    pytest.importorskip("casadi")
    from ppc_gym import comparison, oracle_pick

    monkeypatch.setattr(oracle_pick, "_oracle_dir", lambda: tmp_path / "oracle")
    conditions = {"delay": PlantOptions(command_delay=1)}
    rows = oracle_pick.limit_rows("pick", [0.3, 2.2], conditions, window_s=0.03)
    assert [r["payload_kg"] for r in rows] == [0.3, 2.2]
    for r in rows:
        assert [s["event"] for s in r["steps"]] == ["grasp", "release"]
        assert r["upper"] == max(s["upper"] for s in r["steps"]) and r["converged"]
    assert len(list((tmp_path / "oracle").glob("*.json"))) == 4  # cached: one entry per mass and step
    again = oracle_pick.limit_rows("pick", [0.3, 2.2], conditions, window_s=0.03)
    assert again == rows
    (tmp_path / "limit.json").write_text(json.dumps(rows))
    settings = comparison.Settings(
        task="pick", tuners=("paper",), seeds=(0,), train_payloads=(0.3,), held_out_payloads=(2.2,), variants=("delay",)
    )
    (limit,) = comparison.bound_board(tmp_path, settings)
    assert limit["tuner"] == "limit" and limit["worst_held_out"] == rows[1]["upper"]
    with pytest.raises(ValueError, match="has no pick block"):
        oracle_pick.limit_rows("case2", [0.3], conditions)


def test_pick_error_figure_from_a_small_comparison(tmp_path, monkeypatch):
    from ppc_gym import comparison
    from ppc_gym.pick_report import _median_seed, error_figure, merge, worst_phase, worst_phases
    from ppc_gym.results import read_run

    settings = comparison.Settings(
        task="pick", tuners=("paper", "hand"), seeds=(0,), train_payloads=(0.0,), held_out_payloads=(2.2,),
        variants=("delay",), jobs=1,
    )  # fmt: skip
    for tuner in ("paper", "hand"):  # two runs of compare-tuners, one tuner each, merged into one folder
        comparison.compare_tuners(replace(settings, tuners=(tuner,)), tmp_path / tuner, make_figures=False)
    monkeypatch.setattr(comparison, "write_limit", lambda settings, out: None)  # its rows: the test above
    board = merge([tmp_path / "paper", tmp_path / "hand"], tmp_path / "both", make_figures=False)
    alone = comparison.leaderboard_from_folder(tmp_path / "paper")
    assert [r["worst_held_out"] for r in board if r["tuner"] == "paper"] == [r["worst_held_out"] for r in alone]
    assert {r["tuner"] for r in board} == {"paper", "hand"}
    with pytest.raises(ValueError, match="is in more than one of"):
        merge([tmp_path / "paper", tmp_path / "paper"], tmp_path / "twice")
    tmp_path = tmp_path / "both"
    path = error_figure(tmp_path, 2.2, ("delay",))
    assert path.stat().st_size > 10_000
    runs = [({"max_error_ratio": [v]}, v) for v in (0.5, 0.1, 0.9, 0.3)]
    assert _median_seed(runs)[1] == 0.3  # the lower middle of an even count
    counts = worst_phases(tmp_path)
    assert set(counts) == {("delay", "paper"), ("delay", "hand")} and all(sum(c.values()) == 2 for c in counts.values())
    results, arrays = read_run(tmp_path / "runs" / "paper_seed0" / "delay" / "2.2kg")
    arrays = {**arrays, "e": np.zeros_like(arrays["e"])}
    arrays["e"][np.searchsorted(arrays["t"], results["pick"]["release_s"] + 0.1)] = 1.0  # a worst after the release
    assert worst_phase(results, arrays) == "release"
    arrays["e"][np.searchsorted(arrays["t"], 9.0)] = 2.0  # on the way back, past the release's window
    assert worst_phase(results, arrays) == "back"
    with pytest.raises(ValueError, match="no runs at 1.1 kg on the delay plant"):
        error_figure(tmp_path, 1.1, ("delay",))


def test_ppc_gym_oracle_on_a_pick_task_gives_the_load_steps(tmp_path, monkeypatch, capsys):
    pytest.importorskip("casadi")
    from ppc_gym import oracle_pick
    from ppc_gym.cli import main

    short = lambda task, mass, event, options: oracle_pick.load_step_limit(task, mass, event, options, 0.03)  # noqa: E731
    monkeypatch.setattr(oracle_pick, "cached_load_step_limit", short)
    assert main(["oracle", "pick", "--payload", "2.2", "--command-delay", "--out", str(tmp_path / "l.json")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "after each grasp and release" in lines[0] and "(command delay)" in lines[0]
    steps = [line for line in lines if " kg, " in line]  # IPOPT prints its banner between them
    assert steps[0].startswith("2.2 kg, grasp at 1.733 s: ") and steps[1].startswith("2.2 kg, release at 6.189 s: ")
    rows = json.loads((tmp_path / "l.json").read_text())
    assert [r["event"] for r in rows] == ["grasp", "release"] and all(r["converged"] for r in rows)


def test_vector_env_runs_each_pick_as_its_env_alone():
    """PPCVecEnv (its decisions' physics on two threads) gives two pick episodes, each with its own mass and
    moments, the traces the env gives alone."""
    from ppc_gym.envs.vector import PPCVecEnv

    kwargs = dict(duration_s=2.0, record_trace=True, terminate_on_bound=False, terminate_on_domain_violation=False)
    masses = (2.2, 0.9)  # grasps at 1.73 and 0.90 s
    vec = PPCVecEnv([lambda m=m: gym.make("BaxterShelfPickPPC-v0", payload_kg=m, **kwargs) for m in masses], workers=2)
    vec.seed(0)
    vec.reset()
    action = np.zeros((2, vec.action_space.shape[0]), dtype=np.float32)
    for _ in range(vec.envs[0].unwrapped.max_episode_steps - 1):
        vec.step(action)
    for env, mass in zip(vec.envs, masses):
        alone = gym.make("BaxterShelfPickPPC-v0", payload_kg=mass, **kwargs)
        alone.reset(seed=int(env.unwrapped._np_random_seed))
        for _ in range(alone.unwrapped.max_episode_steps - 1):
            alone.step(action[0])
        q = env.unwrapped.trace().q
        assert env.unwrapped.plant.payload_kg == mass  # grasped, not yet released
        assert np.array_equal(q, alone.unwrapped.trace().q)
    vec.close()


def test_exact_tracking_of_the_whole_pick_stays_within_the_effort_limits(task):
    from ppc_gym.oracle_pick import reference_effort

    empty, loaded = reference_effort(task, 0.0), reference_effort(task, 2.2)
    assert np.all(loaded < 1.0)  # what makes the load steps' limit the whole run's
    assert loaded[1] > 2 * empty[1]  # S1 carries the 2.2 kg while grasped: the schedule is applied
