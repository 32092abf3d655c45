"""The physical-limit oracle: a known optimum on a single torque-limited joint, the replayed optimum
equal to the reported value, the bracket, the disk cache and the input checks."""

import json

import mujoco
import numpy as np
import pytest

pytest.importorskip("casadi")

from ppc_gym import oracle  # noqa: E402
from ppc_gym.plant.sim import Plant, PlantOptions  # noqa: E402

INERTIA = 0.1  # kg m^2 about the hinge
TAU_MAX = 2.0  # N m
V_REF = 1.0  # rad/s: the reference's speed from t = 0
W1 = 0.05  # rad
DT = 1e-3

# One link turning about the vertical axis (gravity plays no part), driven by a torque-limited motor.
JOINT_XML = f"""
<mujoco>
  <option timestep="{DT}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link">
      <joint name="hinge" type="hinge" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="{INERTIA} {INERTIA} {INERTIA}"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="hinge_motor" joint="hinge" ctrlrange="-{TAU_MAX} {TAU_MAX}" ctrllimited="true"/>
  </actuator>
</mujoco>
"""


def joint_plant(options=None):
    return Plant(mujoco.MjModel.from_xml_string(JOINT_XML), options=options)


def ramp(t_end):
    t = np.arange(int(round(t_end / DT)) + 1) * DT
    return t, (V_REF * t)[:, None]


def known_optimum(delay: bool) -> float:
    """Worst |e|/w1 from t = 0 on: full torque from the start is the fastest any trajectory can move
    (v_k <= k a dt, so q_k <= a dt^2 k(k+1)/2 under semi-implicit Euler), so the lag it leaves at its
    worst step is unavoidable, and it is achievable (the joint then catches up without overshoot).
    With a command delay the first applied torque is zero: everything starts one step later."""
    a, k = TAU_MAX / INERTIA, np.arange(1, 400)
    lead = k - 1 if delay else k
    q_fastest = a * DT**2 * lead * (lead + 1) / 2
    return float(np.max(V_REF * k * DT - q_fastest)) / W1


@pytest.mark.parametrize("delay", [False, True])
def test_single_joint_reaches_the_closed_form_limit(delay):
    options = PlantOptions(command_delay=delay)
    t, q_d = ramp(0.3)
    limit = oracle.limit_on_plant(lambda: joint_plant(options), t, q_d, [W1], t_u=0.0, t_end=0.3)
    expected = known_optimum(delay)
    # continuous time: v^2 / (2 a) / w1 = 0.5; the discrete optimum sits within a step's lag of it
    assert abs(expected - 0.5) <= V_REF * DT / W1
    assert limit.converged, limit.status
    assert limit.upper == pytest.approx(expected, rel=1e-5)
    # constant inertia, no gravity moment: the dynamics are affine, the problem an LP, the bound exact
    assert limit.lower_method.startswith("exact"), limit.lower_method
    assert limit.lower == pytest.approx(expected, rel=1e-5)
    assert limit.lower <= limit.upper + 1e-9
    # affine dynamics linearised anywhere are themselves: about holding still, the same LP optimum
    plant = joint_plant(options)
    plant.reset(q_d[0])
    problem = oracle.StartupProblem(plant, t, q_d, [W1], 0.0, 0.3)
    assert oracle.linearised_limit(problem) == pytest.approx(limit.lower, rel=1e-7)


def test_replayed_optimum_matches_the_reported_value():
    """The commands the oracle returns, replayed by hand through a fresh Plant, give the reported
    upper bound, and the solver's own value agrees with the replay (exact discrete dynamics)."""
    options = PlantOptions()
    t, q_d = ramp(0.3)
    q_d = q_d + 0.01 * np.sin(7.0 * t)[:, None]  # a reference the joint can follow after catching up
    limit = oracle.limit_on_plant(lambda: joint_plant(options), t, q_d, [W1], t_u=0.1, t_end=0.3)
    plant = joint_plant(options)
    plant.reset(q_d[0])
    q = [plant.data.qpos[0]]
    for cmd in limit.tau_cmd:
        plant.step(cmd)
        q.append(plant.data.qpos[0])
    e = np.abs(np.array(q) - q_d[:, 0]) / W1
    replayed = e[t >= 0.1].max()
    assert replayed == pytest.approx(limit.upper, abs=1e-12)
    assert limit.solver_value == pytest.approx(limit.upper, abs=1e-6)
    assert np.all(np.abs(limit.tau_cmd) <= TAU_MAX)
    assert limit.lower <= limit.upper + 1e-9
    # judged from t = 0 the limit is the start-up lag; t_u = 0.1 s leaves the joint time to catch up
    from_start = oracle.limit_on_plant(lambda: joint_plant(options), t, q_d, [W1], t_u=0.0, t_end=0.3)
    assert limit.upper < 0.5 * from_start.upper


# The same link turning about a horizontal axis with its mass 0.1 m out (0.98 N m of gravity against
# 2 N m of motor at the start): gravity's moment changes with the angle, so the dynamics are not affine
# and no cheap valid lower bound is claimed.
PENDULUM_XML = JOINT_XML.replace('axis="0 0 1"', 'axis="0 -1 0"').replace(
    'inertial pos="0 0 0"', 'inertial pos="0.1 0 0"'
)


def test_nonlinear_arm_claims_no_lower_bound_and_its_upper_bound_replays():
    t, q_d = ramp(0.2)
    plant = lambda: Plant(mujoco.MjModel.from_xml_string(PENDULUM_XML))  # noqa: E731
    limit = oracle.limit_on_plant(plant, t, q_d, [W1], t_u=0.05, t_end=0.2)
    assert limit.converged, limit.status
    assert limit.lower_method.startswith("none") and limit.lower == 0.0
    # the upper bound is achieved: the returned torques, replayed from rest, give it
    e = np.abs(oracle.replay_errors(plant(), limit.tau_cmd, q_d, np.array([W1]), 0.0))[:, 0]
    assert 0.0 < limit.upper == pytest.approx(e[t >= 0.05].max(), abs=1e-12)
    # gravity fights the start (the reference raises the link from horizontal): a higher limit than without
    free = oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.05, t_end=0.2)
    assert limit.upper > free.upper


def test_warm_start_from_a_neighbouring_optimum_converges_to_the_same_limit():
    """Continuation: a start near the optimum (as a neighbouring payload's is) converges without the
    cold start; multistart runs both and records their values, which agree on this convex problem."""
    t, q_d = ramp(0.3)
    cold = oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.3)
    x_opt = oracle.replay_errors(joint_plant(), cold.tau_cmd, q_d, np.array([W1]), 0.0)[1:].ravel()
    x0 = x_opt + 0.02 * np.random.default_rng(0).standard_normal(x_opt.size)
    warm = oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.3, x0=x0)
    assert [s["start"] for s in warm.starts] == ["neighbouring payload's optimum"]
    assert warm.converged and warm.upper == pytest.approx(cold.upper, rel=1e-6)
    both = oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.3, x0=x0, multistart=True)
    assert len(both.starts) == 2 and all(s["converged"] for s in both.starts)
    assert both.starts[0]["value"] == pytest.approx(both.starts[1]["value"], rel=1e-6)


def test_random_starts_are_solved_cold_and_each_recorded(monkeypatch):
    """Random starts swing the joint before t_u; on this convex problem each converges to the one
    optimum (the closed form's), and all of them are recorded and printed, the best kept."""
    t, q_d = ramp(0.3)
    problem_plant = joint_plant()
    problem_plant.reset(q_d[0])
    problem = oracle.StartupProblem(problem_plant, t, q_d, [W1], 0.1, 0.3)
    swings = [oracle._random_start(problem, seed) - oracle._hold_still(problem) for seed in (0, 1)]
    steps_before = problem.judged[0] - 1
    assert all(np.abs(s[:steps_before]).max() > 0.1 for s in swings) and not np.allclose(*swings)
    assert all(np.allclose(s[steps_before:], s[-1]) for s in swings)  # held from t_u on
    real, ipopt_starts = oracle.solve_upper, []

    def recorded(problem, x0=None, mu_init=0.1, **kwargs):
        ipopt_starts.append((None if x0 is None else np.array(x0), mu_init, kwargs.get("max_iter", oracle.MAX_ITER)))
        return real(problem, x0=x0, mu_init=mu_init, **kwargs)

    monkeypatch.setattr(oracle.limits, "solve_upper", recorded)  # where limit_on_plant calls it
    limit = oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.1, t_end=0.3, random_starts=2)
    assert [s["start"] for s in limit.starts] == ["held still", "random start 0", "random start 1"]
    # each random start is IPOPT's starting point, solved cold (the cold barrier parameter and iterations;
    # a restart from where IPOPT stopped may follow any start)
    assert ipopt_starts[0][0] is None
    for seed in (0, 1):
        x_random = oracle._random_start(problem, seed)
        used = [(mu, it) for x0, mu, it in ipopt_starts if x0 is not None and np.array_equal(x0, x_random)]
        assert used == [(0.1, oracle.MAX_ITER)], (seed, used)
    assert all(s["converged"] for s in limit.starts)
    values = [s["value"] for s in limit.starts]
    assert max(values) - min(values) < 1e-6 and limit.solver_value == pytest.approx(min(values), abs=1e-12)
    assert "random start 1" in oracle.format_limit(limit)
    with pytest.raises(ValueError, match="random_starts must be a whole number >= 0, got -1"):
        oracle.limit_on_plant(joint_plant, t, q_d, [W1], random_starts=-1)


def test_payloads_are_solved_heaviest_first_each_warm_from_the_last(tmp_path, monkeypatch):
    """physical_limits on Case 1 with the solver replaced by a recorder: the heaviest payload cold,
    every lighter one warm from the one before, results in the caller's order and cached; a payload
    asked for later starts from the nearest cached one."""
    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path))
    calls = []

    def fake_limit(make_plant, t, q_d, w1, payload_kg, t_u, t_end, x0=None, **starts):
        calls.append((payload_kg, x0 is not None))
        n, steps = len(w1), int(round(t_end / make_plant().dt))
        return oracle.Limit(
            lower=0.0,
            upper=payload_kg / 10,
            solver_value=payload_kg / 10,
            converged=True,
            status="recorded",
            iterations=0,
            wall_s=0.0,
            t_u=t_u,
            t_end=t_end,
            payload_kg=payload_kg,
            joints=[],
            upper_per_joint=[],
            predicted_decrease=0.0,
            tau_cmd=np.zeros((steps, n)),
        )

    monkeypatch.setattr(oracle.limits, "limit_on_plant", fake_limit)  # where physical_limits calls it
    limits = oracle.physical_limits("case1", [0.0, 2.2, 1.2])
    assert [lim.payload_kg for lim in limits] == [0.0, 2.2, 1.2]
    assert calls == [(2.2, False), (1.2, True), (0.0, True)]
    assert oracle.physical_limits("case1", [1.2, 0.0])[0].upper == pytest.approx(0.12)
    assert len(calls) == 3  # read from the cache
    oracle.physical_limit("case1", 1.8)
    assert calls[-1] == (1.8, True)  # warm from a cached neighbour


def test_limit_is_cached_per_inputs(tmp_path, monkeypatch):
    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path))
    calls = []
    t, q_d = ramp(0.2)

    def compute():
        calls.append(1)
        return oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.2)

    path = tmp_path / "oracle" / "entry.json"
    first = oracle._cached(path, "key-a", compute)
    again = oracle._cached(path, "key-a", compute)
    assert len(calls) == 1
    assert again.summary() == first.summary()
    np.testing.assert_array_equal(again.tau_cmd, first.tau_cmd)
    assert json.loads(path.read_text())["key"] == "key-a"
    with pytest.warns(UserWarning, match="made for inputs key-a"):
        oracle._cached(path, "key-b", compute)  # other inputs: recomputed, not read
    assert len(calls) == 2


def test_bad_window_is_a_clear_error():
    t, q_d = ramp(0.2)
    with pytest.raises(ValueError, match="t_end must exceed t_u"):
        oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.2, t_end=0.1)
    with pytest.raises(ValueError, match="t_end must lie within the reference"):
        oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.5)


def test_comparison_carries_the_limit_row_and_draws_it(tmp_path, monkeypatch):
    """compare-tuners with limit on: one "limit" leaderboard row per variant from the oracle's rows
    (worst over held-out and training payloads apart), OUT/limit.json, and the line in the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ppc_gym import comparison

    uppers = {0.0: 0.01, 0.3: 0.05, 1.8: 0.4, 2.2: 0.5}

    def fake_rows(task_name, payloads, variants):
        assert task_name == "case1" and sorted(payloads) == sorted(uppers)
        return [
            {
                "tuner": "limit",
                "variant": v,
                "payload_kg": p,
                "worst_error_ratio": uppers[p],
                "lower": uppers[p] / 2,
                "upper": uppers[p],
                "gap": uppers[p] / 2,
                "converged": True,
                "window_s": [0.1, 0.4],
                "noise_ignored": False,
            }
            for v in variants
            for p in payloads
        ]

    monkeypatch.setattr(oracle, "limit_rows", fake_rows)
    settings = comparison.Settings(
        task="case1", train_payloads=(0.0, 1.8), held_out_payloads=(0.3, 2.2), variants=("ideal", "delay"), limit=True
    )
    comparison.write_limit(settings, tmp_path)
    board = comparison.bound_board(tmp_path, settings)
    assert [r["variant"] for r in board] == ["ideal", "delay"]
    assert all(r["tuner"] == "limit" for r in board)
    assert board[0]["worst_held_out"] == 0.5 and board[0]["worst_train"] == 0.4
    assert board[0]["worst_held_out_min"] == 0.25 and board[0]["worst_held_out_max"] == 0.5  # both bounds
    assert set(comparison.LEADERBOARD_FIELDS) <= set(board[0])
    assert "| limit | bound | 0.500 [lower bound 0.250] |" in comparison.markdown(board, settings)
    assert len(json.loads((tmp_path / "limit.json").read_text())) == 8
    # the aims are a tuner's to meet: the limit row is named as the bound, never as the best tuner
    tuner = {f: 1.0 for f in comparison.LEADERBOARD_FIELDS} | {"variant": "ideal", "payloads": 4}
    tuner |= {"tuner": "hand", "worst_held_out": 0.9, "worst_train": 0.8, "held_payloads": 4}
    said = comparison.aims([tuner, *board], ["ideal"])
    assert "not met by hand: worst held-out 0.900" in said and "better than 0.500" in said, said
    fig, ax = plt.subplots()
    assert comparison._draw_limit(ax, tmp_path, "delay") and not comparison._draw_limit(ax, tmp_path, "noise")
    line = [ln for ln in ax.get_lines() if ln.get_label().startswith("physical limit")]
    assert len(line) == 1 and list(line[0].get_ydata()) == [0.01, 0.05, 0.4, 0.5]
    lower = [ln for ln in ax.get_lines() if ln.get_label().startswith("its proven lower bound")]
    assert len(lower) == 1 and list(lower[0].get_ydata()) == [0.005, 0.025, 0.2, 0.25]
    plt.close(fig)


def test_ctrl_c_inside_ipopt_stops_the_oracle(monkeypatch):
    """IPOPT catches SIGINT itself and returns "User_Requested_Stop"; the oracle must stop there too
    (it went on with the next start and wrote its result)."""
    ca = oracle._casadi()
    real = ca.nlpsol

    def stopped_by_the_user(*args, **kwargs):
        solver = real(*args, **kwargs)

        class Stopped:
            def __call__(self, **kw):
                return solver(**kw)

            def stats(self):
                return {**solver.stats(), "return_status": "User_Requested_Stop", "success": False}

        return Stopped()

    monkeypatch.setattr(ca, "nlpsol", stopped_by_the_user)
    t, q_d = ramp(0.1)
    with pytest.raises(KeyboardInterrupt):
        oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.1)


def test_ctrl_c_inside_the_torque_callback_stops_the_oracle(monkeypatch):
    """A Ctrl-C that lands in the Python torque callback IPOPT calls is caught by casadi, which only
    warns: the oracle went on, finished its starts and returned (and cached) an unconverged limit. It
    must raise KeyboardInterrupt, and soon (IPOPT's further calls fail at once)."""
    calls = []
    real = oracle.StartupProblem.torques

    def torques(self, x):
        calls.append(1)
        if len(calls) == 5:
            raise KeyboardInterrupt
        return real(self, x)

    monkeypatch.setattr(oracle.StartupProblem, "torques", torques)
    t, q_d = ramp(0.1)
    with pytest.raises(KeyboardInterrupt):
        oracle.limit_on_plant(joint_plant, t, q_d, [W1], t_u=0.0, t_end=0.1)
    assert len(calls) == 5  # nothing evaluated the torques after the interrupt


def test_shipped_limit_rows_are_the_worst_of_the_shipped_limit_json():
    """docs/results/tuners_case1 carries the physical limit (its limit.json, `ppc-gym oracle` rows): each
    limit row of its leaderboard is the worst of its variant's limits, held-out and training payloads
    apart, every one converged."""
    import csv

    from ppc_gym.data import data_dir

    results = data_dir("tuning").parent / "docs" / "results" / "tuners_case1"
    rows = list(csv.DictReader((results / "leaderboard.csv").open()))
    settings = json.loads((results / "settings.json").read_text())
    limits = json.loads((results / "limit.json").read_text())
    assert all(r["converged"] for r in limits)
    limit_rows = [r for r in rows if r["tuner"] == "limit"]
    assert {r["variant"] for r in limit_rows} == {r["variant"] for r in limits}
    for row in limit_rows:
        mine = [r for r in limits if r["variant"] == row["variant"]]
        held = [r for r in mine if r["payload_kg"] in settings["held_out_payloads"]]
        train = [r["upper"] for r in mine if r["payload_kg"] in settings["train_payloads"]]
        assert float(row["worst_held_out"]) == max(r["upper"] for r in held)
        assert float(row["worst_held_out_min"]) == max(r["lower"] for r in held)
        assert float(row["worst_train"]) == max(train)
