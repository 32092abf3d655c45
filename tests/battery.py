"""A battery of bad inputs, tried as a new user would: env kwargs, actions, reset options, task
YAML files, gain files and CLI flags. Each case runs in a forked child, so that a crash (a signal
such as SIGSEGV) is counted instead of ending the battery. An outcome is

    clear    a ValueError (or `ppc-gym: error:` / a usage error, exit 2) whose message names the
             argument and the value given (the strings a case lists)
    unclear  any other exception (a traceback, a library's text), or a message without those names
    silent   accepted: no error at all
    crash    the child died of a signal

`python tests/battery.py` prints the counts and each case that is not clear; it uses public
APIs only, so it runs against any revision (PYTHONPATH=OLD_CHECKOUT python tests/battery.py).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import signal
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ARM = HERE / "assets" / "three_link_arm.xml"
T = np.linspace(0.0, 2.0, 41)
ARM_REFERENCE = {
    "t": T,
    "q_d": np.stack([0.4 * np.sin(np.pi * T / 2), -0.5 * np.sin(np.pi * T / 2), 0.3 * np.sin(np.pi * T)], axis=1),
}
ARM_KWARGS = {"model_xml": str(ARM), "reference": ARM_REFERENCE, "w1": 0.05, "duration_s": 0.2}
PLAN = {
    "start": [0.3, 0.3, 0.2],
    "goal": [-0.8, -0.5, -0.3],
    "planner": {"algorithm": "rrtconnect", "time_limit_s": 5.0},
    "bounds": {"samples": 100, "configurations": 1, "certify_points": 5, "certify_samples": 5},
}
NAN, INF = float("nan"), float("inf")


class Rejected(Exception):
    """A CLI call that exited 2 with a message (how the CLI rejects)."""


class Accepted(Exception):
    """Accepted, and a non-finite number came out (a silent acceptance too)."""


def make_env(**kwargs):
    import gymnasium as gym

    import ppc_gym  # noqa: F401

    return gym.make("PPCTracking-v0", **{**ARM_KWARGS, **kwargs})


def env_case(**kwargs):
    def run():
        env = make_env(**kwargs)
        env.reset(seed=0)
        _, reward, *_ = env.step(np.zeros(9))
        if not math.isfinite(reward):
            raise Accepted(f"accepted, and the reward is {reward}")

    return run


def action_case(action):
    def run():
        env = make_env()
        env.reset(seed=0)
        env.step(action)

    return run


def reset_case(options):
    def run():
        env = make_env()
        env.reset(seed=0, options=options)

    return run


def cli_case(*argv, out: bool = True):
    def run():
        from ppc_gym.cli import main

        args = list(argv) + (["--out", str(Path(WORK) / f"out_{abs(hash(argv))}")] if out else [])
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = main(args)
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code
        if code == 2:
            raise Rejected(err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else "")
        if code:
            raise RuntimeError(f"exit {code}: {err.getvalue()[-300:]}")

    return run


WORK = tempfile.mkdtemp(prefix="ppc_battery_")


def _file(name: str, text: str) -> str:
    path = Path(WORK) / name
    path.write_text(text)
    return str(path)


CASE1 = (Path(__file__).resolve().parents[1] / "envs" / "BaxterFreeSinePPC-v0.yaml").read_text()
SHELF = (Path(__file__).resolve().parents[1] / "envs" / "BaxterShelfPPC-v0.yaml").read_text()
GAINS = "controller: ppc\nt_u: 0.1\nw2: 3.0\na: 10\nc: 30\n"


def task_yaml(name: str, old: str, new: str, base: str = CASE1) -> str:
    assert old in base, old
    return _file(
        f"task_{name}.yaml", base.replace(old, new, 1).replace("case: case1\n", "").replace("case: case2\n", "")
    )


def gain_yaml(name: str, text: str) -> str:
    return _file(f"gains_{name}.yaml", text)


def cases() -> list[tuple[str, object, tuple[str, ...]]]:
    """(name, thunk, strings a clear message contains)."""
    c = []
    # --- env kwargs ---------------------------------------------------------------------------------
    for key, values in {
        "decision_interval": [0, -3, 2.5, NAN, INF, "10", True],
        "effort_weight": [NAN, INF, -1.0, "x"],
        "violation_penalty": [NAN, -INF, "x"],
        "domain_margin": [NAN, 1.5, "x"],
        "t_u": [NAN, -1.0, INF, True, "0.1"],
        "halt_limit": [-1.0, 0.0, NAN, [0.1, 0.1]],
        "payload_kg": [NAN, -1.0, 99.0, "x", INF],
        "payload_range": [(NAN, 1.0), (2.0, 1.0), "ab", (0.0, INF)],
        "payload_choices": [[], [NAN], [0.0, -1.0], "ab", 1.0, [0.0, 99.0]],
        "duration_s": [NAN, -1.0, 0.0, "x"],
        "speed_limit": [NAN, -1.0, 0.0, "x", INF],
        "w1": [NAN, -1.0, 0.0, INF, "x"],
        "a_range": [(NAN, 1.0), (0.0, 1.0), "x"],
        "width": [0, -5, NAN, "x"],
        "height": [0, "x"],
        "render_mode": ["foo"],
        "decision": ["foo", 3],
        "initial_gains": [
            {"a": NAN, "c": 30.0, "w2": 3.0},
            {"a": 10.0, "c": 30.0},
            {"a": "x", "c": 30.0, "w2": 3.0},
            {"a": 10.0, "c": -INF, "w2": 3.0},
        ],
    }.items():
        for v in values:
            shown = key if isinstance(v, (dict, list, tuple)) else repr(v) if isinstance(v, str) else str(v)
            names = (key,) if isinstance(v, (dict, list, tuple)) else (key, shown.strip("'"))
            c.append((f"env {key}={v!r}", env_case(**{key: v}), names))
    for key, value in (
        ("gravity_compensation", "no"),
        ("terminate_on_domain_violation", "no"),
        ("record_trace", 2),
        ("terminate_on_bound", "yes"),
        ("plant_options", {"q_noise_std": 0.1}),
        ("joints", ["knee"]),
        ("model_xml", "/nowhere/arm.xml"),
        ("reference", [1, 2, 3]),
        ("task", "NoSuchTask-v0"),
    ):
        names = (key,) if key != "task" else ("NoSuchTask-v0",)
        kwargs = {key: value} if key != "task" else {"task": value, "model_xml": None, "reference": None, "w1": None}
        c.append((f"env {key}={value!r}", env_case(**kwargs), names))
    if not os.environ.get("DISPLAY"):
        c.append(("env render_mode='human' (no display)", _human(), ("render_mode", "display")))
    for where, ref in {
        "start NaN": {**PLAN, "start": [NAN, 0.3, 0.2]},
        "goal inf": {**PLAN, "goal": [-0.8, INF, -0.3]},
        "start string": {**PLAN, "start": ["a", 0.3, 0.2]},
        "goal shape": {**PLAN, "goal": [0.1, 0.2]},
        "start outside limits": {**PLAN, "start": [9.0, 0.3, 0.2]},
        "goal in collision": {**PLAN, "goal": [1.2, 0.4, 0.2]},
    }.items():
        key = "start" if "start" in where else "goal"
        c.append((f"env reference {where}", env_case(reference=ref, w1=None, duration_s=None, speed_limit=2.0), (key,)))
    c.append(("env reference q_d NaN", env_case(reference={"t": T, "q_d": np.full((T.size, 3), NAN)}), ("q_d", "nan")))
    c.append(
        (
            "env reference t NaN",
            env_case(reference={"t": np.full(T.size, NAN), "q_d": ARM_REFERENCE["q_d"]}),
            ("t", "nan"),
        )
    )
    c.append(
        (
            "env reference t decreasing",
            env_case(reference={"t": T[::-1], "q_d": ARM_REFERENCE["q_d"]}),
            ("t", "increase"),
        )
    )
    # --- actions ------------------------------------------------------------------------------------
    for label, action in {
        "NaN": np.full(9, NAN),
        "inf": np.full(9, INF),
        "complex": np.full(9, 0.5 + 1j),
        "strings": np.array(["0.5"] * 9),
        "list of strings": ["a"] * 9,
        "wrong shape": np.zeros(4),
        "None": None,
        "object": np.array([object()] * 9),
        "dict": {"a": 1},
        "2-d": np.zeros((3, 3)),
    }.items():
        c.append((f"action {label}", action_case(action), ("action",)))
    for options, names in (
        ({"payload": NAN}, ("payload", "nan")),
        ({"payload": "x"}, ("payload", "x")),
        ({"payload": -2.0}, ("payload", "-2")),
        ({"mass": 1.0}, ("mass",)),
        ("x", ("options", "x")),
    ):
        c.append((f"reset options {options}", reset_case(options), names))
    # --- task YAML files (through `ppc-gym run FILE`) --------------------------------------------------
    c += [
        (
            "task malformed YAML",
            cli_case("run", _file("task_bad.yaml", "id: [unclosed\nmodel: x\n")),
            ("task_bad.yaml",),
        ),
        ("task not a mapping", cli_case("run", _file("task_list.yaml", "- 1\n- 2\n")), ("task_list.yaml",)),
        (
            "task duration_s nan",
            cli_case("run", task_yaml("dnan", "duration_s: 10.0", "duration_s: .nan")),
            ("duration_s", "nan"),
        ),
        (
            "task duration_s inf",
            cli_case("run", task_yaml("dinf", "duration_s: 10.0", "duration_s: .inf")),
            ("duration_s", "inf"),
        ),
        (
            "task duration_s string",
            cli_case("run", task_yaml("dstr", "duration_s: 10.0", "duration_s: ten")),
            ("duration_s", "ten"),
        ),
        ("task w1 NaN", cli_case("run", task_yaml("w1nan", "w1: [0.05,", "w1: [.nan,")), ("w1", "nan")),
        ("task w1 string", cli_case("run", task_yaml("w1str", "w1: [0.05,", "w1: [abc,")), ("w1", "abc")),
        (
            "task payload_kg string",
            cli_case("run", task_yaml("pstr", "payload_kg: 0.0", "payload_kg: heavy")),
            ("payload_kg", "heavy"),
        ),
        (
            "task payload_kg NaN",
            cli_case("run", task_yaml("pnan", "payload_kg: 0.0", "payload_kg: .nan")),
            ("payload", "nan"),
        ),
        (
            "task speed_limit NaN",
            cli_case("run", task_yaml("vnan", "speed_limit: [3.5,", "speed_limit: [.nan,")),
            ("speed_limit", "nan"),
        ),
        (
            "task amplitude NaN",
            cli_case("run", task_yaml("anan", "amplitude: [1.0,", "amplitude: [.nan,")),
            ("amplitude", "nan"),
        ),
        ("task period 0", cli_case("run", task_yaml("p0", "period_s: [10.0,", "period_s: [0.0,")), ("period_s", "0")),
        (
            "task reference kind",
            cli_case("run", task_yaml("kind", "kind: sinusoid", "kind: spline")),
            ("kind", "spline"),
        ),
        (
            "task start NaN",
            cli_case("run", task_yaml("snan", "start: [0.0,", "start: [.nan,", SHELF)),
            ("start", "nan"),
        ),
        (
            "task start string",
            cli_case("run", task_yaml("sstr", "start: [0.0,", "start: [zero,", SHELF)),
            ("start", "zero"),
        ),
        (
            "task goal outside the joint limits (PlanningError)",
            cli_case("run", task_yaml("glim", "goal: [-0.934,", "goal: [9.0,", SHELF)),
            ("goal", "9.0"),
        ),
        (
            "task accel_limit NaN",
            cli_case("run", task_yaml("acc", "accel_limit: 2.0", "accel_limit: .nan", SHELF)),
            ("accel_limit", "nan"),
        ),
        (
            "task samples 2.5",
            cli_case("run", task_yaml("smp", "samples: 3000", "samples: 2.5", SHELF)),
            ("samples", "2.5"),
        ),
        (
            "task certify_shrink yes",
            cli_case("run", task_yaml("shr", "certify_shrink: true", "certify_shrink: 'yes'", SHELF)),
            ("certify_shrink", "yes"),
        ),
        (
            "task time_limit_s inf",
            cli_case("run", task_yaml("tl", "time_limit_s: 600.0", "time_limit_s: .inf", SHELF)),
            ("time_limit_s", "inf"),
        ),
        (
            "task planner unknown key",
            cli_case("run", task_yaml("pk", "margin: 0.02", "margins: 0.02", SHELF)),
            ("margins",),
        ),
        ("task unknown key", cli_case("run", task_yaml("uk", "payload_kg: 0.0", "payload: 0.0")), ("payload",)),
        ("task missing w1", cli_case("run", task_yaml("mw", "w1: [0.05,", "w_1: [0.05,")), ("w1",)),
        ("task labels mismatch", cli_case("run", task_yaml("lab", "labels: [S0, S1,", "labels: [S1,")), ("labels",)),
    ]
    # --- gain files (through `ppc-gym run case1 --gains FILE`) -----------------------------------------
    for label, text, names in (
        ("t_u true", GAINS.replace("t_u: 0.1", "t_u: true"), ("t_u", "True")),
        ("t_u NaN", GAINS.replace("t_u: 0.1", "t_u: .nan"), ("t_u", "nan")),
        ("t_u negative", GAINS.replace("t_u: 0.1", "t_u: -1"), ("t_u", "-1")),
        ("t_u string", GAINS.replace("t_u: 0.1", "t_u: soon"), ("t_u", "soon")),
        ("a NaN", GAINS.replace("a: 10", "a: .nan"), ("'a'", "nan")),
        ("a string", GAINS.replace("a: 10", "a: [x, 1, 1, 1, 1, 1, 1]"), ("'a'", "x")),
        ("a wrong length", GAINS.replace("a: 10", "a: [1, 2]"), ("'a'", "7")),
        ("c negative", GAINS.replace("c: 30", "c: -5"), ("c", "-5")),
        ("w2 inf", GAINS.replace("w2: 3.0", "w2: .inf"), ("w2", "inf")),
        ("controller unknown", GAINS.replace("controller: ppc", "controller: lqr"), ("controller", "lqr")),
        ("unknown key", GAINS + "gamma: 1\n", ("gamma",)),
        ("malformed YAML", "controller: [ppc\n", ("gains_malformed",)),
        ("not a mapping", "- ppc\n", ("gains_list",)),
    ):
        fname = {"malformed YAML": "malformed", "not a mapping": "list"}.get(label, label.replace(" ", "_"))
        c.append((f"gains {label}", cli_case("run", "case1", "--gains", gain_yaml(fname, text)), names))
    # --- CLI flags -----------------------------------------------------------------------------------
    a_file = _file("a_file", "x")
    c += [
        ("cli --q-noise nan", cli_case("run", "case1", "--q-noise", "nan"), ("--q-noise", "nan")),
        ("cli --dq-noise inf", cli_case("run", "case1", "--dq-noise", "inf"), ("--dq-noise", "inf")),
        ("cli --q-noise -1", cli_case("run", "case1", "--q-noise", "-1"), ("--q-noise", "-1")),
        ("cli --payload nan", cli_case("run", "case1", "--payload", "nan"), ("--payload", "nan")),
        ("cli --payload abc", cli_case("run", "case1", "--payload", "abc"), ("--payload", "abc")),
        ("cli --payload 5", cli_case("run", "case1", "--payload", "5"), ("payload", "5")),
        ("cli --seed x", cli_case("run", "case1", "--seed", "x"), ("--seed", "x")),
        ("cli --seed -1", cli_case("run", "case1", "--seed", "-1"), ("seed", "-1")),
        (
            "cli compare --controllers missing.yaml",
            cli_case("compare", "case1", "--controllers", "missing.yaml"),
            ("missing.yaml",),
        ),
        ("cli train-rl --config missing", cli_case("train-rl", "--config", "nowhere_rl"), ("nowhere_rl",)),
        ("cli --out an existing file", cli_case("run", "case1", "--out", a_file, out=False), ("--out", "a_file")),
        ("cli --out below a file", cli_case("run", "case1", "--out", a_file + "/sub", out=False), ("--out", "a_file")),
        (
            "cli --out read-only",
            cli_case("run", "case1", "--out", "/proc/ppc_gym_out", out=False),
            ("--out", "/proc/ppc_gym_out"),
        ),
        ("cli task unknown", cli_case("run", "case9"), ("task", "case9")),
        ("cli task file missing", cli_case("run", str(Path(WORK) / "none.yaml")), ("none.yaml",)),
        ("cli --controller unknown", cli_case("run", "case1", "--controller", "lqr"), ("lqr",)),
        ("cli compare --payload 0,nan", cli_case("compare", "case1", "--payload", "0,nan"), ("--payload", "nan")),
        ("cli compare --payload ,", cli_case("compare", "case1", "--payload", ","), ("--payload", ",")),
        ("cli compare --controllers ,", cli_case("compare", "case1", "--controllers", ","), ("--controllers",)),
        ("cli sweep --min nan", cli_case("sweep", "case1", "--min", "nan"), ("--min", "nan")),
        ("cli sweep --points 0", cli_case("sweep", "case1", "--points", "0"), ("--points", "0")),
        ("cli sweep --min 2 --max 1", cli_case("sweep", "case1", "--min", "2", "--max", "1"), ("--min", "2")),
        (
            "cli tune --storage bogus",
            cli_case("tune", "case1", "--storage", "bogus://", "--trials", "1"),
            ("--storage", "bogus://"),
        ),
        (
            "cli tune --storage unparsable",
            cli_case("tune", "case1", "--storage", "not a url", "--trials", "1"),
            ("--storage", "not a url"),
        ),
        ("cli tune --trials -1", cli_case("tune", "case1", "--trials", "-1"), ("--trials", "-1")),
        (
            "cli tune --space missing",
            cli_case("tune", "case1", "--space", "nowhere.yaml", "--trials", "1"),
            ("nowhere.yaml",),
        ),
        ("cli train-rl --timesteps 0", cli_case("train-rl", "--timesteps", "0"), ("--timesteps", "0")),
    ]
    return c + round_three_cases() + any_arm_cases()


def _binary(name: str) -> str:
    path = Path(WORK) / name
    path.write_bytes(b"controller: ppc\n\xff\xfe\x00\x01\x80binary\n")
    return str(path)


def plant_options_case(**options):
    def run():
        from ppc_gym.plant.sim import PlantOptions

        env_case(plant_options=PlantOptions(**options))()

    return run


def gains_to_action_case(**gains):
    def run():
        make_env().unwrapped.gains_to_action(**{"a": 10.0, "c": 30.0, "w2": 3.0, **gains})

    return run


def vec_env_case(actions, **kwargs):
    def run():
        from ppc_gym.envs.vector import make_ppc_vec_env

        venv = make_ppc_vec_env("PPCTracking-v0", 2, env_kwargs=ARM_KWARGS, **kwargs)
        venv.reset()
        venv.step(actions)

    return run


def round_three_cases() -> list[tuple[str, object, tuple[str, ...]]]:
    """Issue 27's third round (docs/reliability.md, "Round three"): each was silent or unclear before."""
    short_task = task_yaml("short", "duration_s: 10.0", "duration_s: 0.5")
    heavy = _file(
        "space_heavy.yaml",
        "controller: ppc\nbase: ppc_paper_case1\na: [2, 60]\nc: [5, 400]\n"
        "w2: [0.5, 10]\npayloads: [0.0, 5.0]\nviolation_penalty: 10\n",
    )
    return [
        (
            "gains key given twice",
            cli_case("run", "case1", "--gains", gain_yaml("dup", GAINS + "t_u: 0.2\n")),
            ("gains_dup.yaml", "'t_u'", "twice"),
        ),
        (
            "gains file not UTF-8",
            cli_case("run", "case1", "--gains", _binary("gains_binary.yaml")),
            ("gains_binary.yaml", "UTF-8"),
        ),
        (
            "gains t_u 20 on a 0.5 s task",
            cli_case("run", short_task, "--gains", gain_yaml("tu20", GAINS.replace("t_u: 0.1", "t_u: 20"))),
            ("gains_tu20.yaml", "t_u", "20", "0.5 s"),
        ),
        ("env t_u past the run's end", env_case(t_u=20.0), ("t_u", "20")),
        ("gains_to_action a=inf", gains_to_action_case(a=INF), ("gain a", "inf")),
        ("gains_to_action a=-5", gains_to_action_case(a=-5.0), ("gain a", "-5")),
        ("gains_to_action w2=nan", gains_to_action_case(w2=NAN), ("gain w2", "nan")),
        ("env w1 wider than a joint's range", env_case(w1=100.0), ("w1", "100", "shoulder")),
        (
            "task w1 wider than a joint's range",
            cli_case("run", task_yaml("w1wide", "w1: [0.05,", "w1: [100.0,")),
            ("w1", "100", "right_s0"),
        ),
        (
            "gains PID P negative",
            cli_case("run", "case1", "--gains", gain_yaml("pidneg", "controller: pid\nP: -5\nI: 0\nD: 1\n")),
            ("gains_pidneg.yaml", "'P'", "-5"),
        ),
        ("cli --q-noise 10", cli_case("run", "case1", "--q-noise", "10"), ("--q-noise", "10", "0.1")),
        ("cli --dq-noise 100", cli_case("run", "case1", "--dq-noise", "100"), ("--dq-noise", "100", "10")),
        ("env plant_options q_noise_std 10", plant_options_case(q_noise_std=10.0), ("q_noise_std", "10", "0.1")),
        (
            "cli compare-tuners --tuners os:getcwd",
            cli_case("compare-tuners", "case1", "--tuners", "os:getcwd"),
            ("os:getcwd", "class", "tune"),
        ),
        (
            "cli compare-tuners optuna-cmaes with a budget below its hand set's cost",
            cli_case(
                "compare-tuners",
                "case1",
                "--tuners",
                "optuna-cmaes",
                "--seeds",
                "0",
                "--budget",
                "200",
                "--variants",
                "ideal",
                "--held-out",
                "2.2",
            ),
            ("budget", "240", "200"),
        ),
        (
            "tune --space whose payloads exceed the task's",
            cli_case("tune", "case1", "--space", heavy, "--trials", "1"),
            ("space_heavy.yaml", "'payloads'", "5.0", "2.2"),
        ),
        ("vec env too few actions", vec_env_case(np.zeros((1, 9))), ("actions", "(2, 9)", "(1, 9)")),
        ("vec env workers 'x'", vec_env_case(np.zeros((2, 9)), workers="x"), ("workers", "x")),
        ("env joints []", env_case(joints=[]), ("joints", "[]")),
        (
            "env reference shorter than a control period",
            env_case(reference={"t": [0.0, 0.0005], "q_d": [[0.0] * 3, [0.1] * 3]}, duration_s=None, t_u=1e-4),
            ("reference", "0.0005"),
        ),
        (
            "env reference start == goal",
            env_case(reference={**PLAN, "goal": PLAN["start"]}, w1=None, duration_s=None, speed_limit=2.0),
            ("start and goal are the same",),
        ),
    ]


# Issue 24 ("Any arm, round two"): two-link arms with what other packages' MJCF files carry
TWO_LINK = """<mujoco model="{name}">
  <compiler angle="radian"/>
  <option timestep="0.001"/>
  <default><joint type="hinge" axis="0 1 0" {limits}/><geom type="capsule" size="0.03" contype="0" conaffinity="0"/></default>
  <worldbody>
    {base_open}
    <body name="upper" pos="0 0 0.5"><joint name="shoulder"/><geom fromto="0 0 0 0.3 0 0" mass="1"/><site name="s1" pos="0.1 0 0"/>
      <body name="lower" pos="0.3 0 0"><joint name="elbow"/><geom fromto="0 0 0 0.3 0 0" mass="0.5"/><site name="s2" pos="0.1 0 0"/>
      </body>
    </body>
    {base_close}
  </worldbody>
  {extra}
  <actuator><motor name="m1" joint="shoulder" ctrlrange="-20 20"/><motor name="m2" joint="elbow" ctrlrange="-10 10"/></actuator>
</mujoco>
"""


def two_link(
    name: str, extra: str = "", base_open: str = "", base_close: str = "", limits: str = 'range="-2 2"'
) -> str:
    text = TWO_LINK.format(name=name, extra=extra, base_open=base_open, base_close=base_close, limits=limits)
    return _file(f"{name}.xml", text)


def arm_case(model: str, reference=None, **kwargs):
    t = np.linspace(0.0, 1.0, 11)
    reference = reference or {"t": t, "q_d": np.stack([0.2 * t, -0.1 * t], axis=1)}

    def run():
        env = make_env(model_xml=model, reference=reference, w1=0.1, duration_s=None, **kwargs)
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape))

    return run


def any_arm_cases() -> list[tuple[str, object, tuple[str, ...]]]:
    """Issue 24's "accepted without a word" and "unclear errors" (docs/arms.md): each was silent or unclear."""
    weld = two_link("weld", '<equality><weld name="hold_lower" body1="lower"/></equality>')
    coupled = two_link("joint_eq", '<equality><joint name="gearing" joint1="elbow" joint2="shoulder"/></equality>')
    tendon = two_link(
        "tendon",
        '<tendon><fixed name="limit_sum" limited="true" range="-0.1 0.1"><joint joint="shoulder" coef="1"/>'
        '<joint joint="elbow" coef="1"/></fixed></tendon>',
    )
    planar_base = two_link(
        "planar_base",
        base_open='<body name="cart"><joint name="base_x" type="slide" axis="1 0 0"/>'
        '<joint name="base_z" type="slide" axis="0 0 1"/><joint name="base_yaw" axis="0 1 0"/>'
        '<geom type="box" size="0.1 0.1 0.05" mass="5"/>',
        base_close="</body>",
    )
    passive = two_link(
        "passive_shoulder",
        base_open='<body name="mount" pos="0 0 0.2"><joint name="free_swing" axis="1 0 0"/>'
        '<geom fromto="0 0 0 0 0 0.3" mass="0.5"/>',
        base_close="</body>",
    )
    unlimited = two_link("unlimited", limits="")
    t = np.linspace(0.0, 1.0, 11)
    two = np.stack([0.2 * t, -0.1 * t], axis=1)
    return [
        ("env weld on a controlled link", arm_case(weld), ("model_xml", "hold_lower", "weld")),
        ("env joint equality coupling controlled joints", arm_case(coupled), ("model_xml", "gearing", "joint")),
        ("env limited tendon over controlled joints", arm_case(tendon), ("model_xml", "limit_sum", "tendon")),
        ("env planar floating base of slide joints", arm_case(planar_base), ("base_x", "base_z", "passive_joints")),
        ("env passive joint above the arm", arm_case(passive), ("free_swing", "passive_joints")),
        ("env joints by index", env_case(joints=[0, 1, 2]), ("joints", "0", "shoulder")),
        (
            "env reference t in milliseconds",
            env_case(reference={**ARM_REFERENCE, "t": 1000 * T}, duration_s=None),
            ("reference 't'", "2000", "seconds"),
        ),
        (
            "env reference with both t/q_d and start/goal",
            env_case(reference={**ARM_REFERENCE, "start": PLAN["start"], "goal": PLAN["goal"]}),
            ("reference", "both", "'start'"),
        ),
        (
            "env reference in degrees on unlimited joints",
            arm_case(unlimited, {"t": t, "q_d": np.degrees(two) * 5}),
            ("reference q_d", "radians", "shoulder", "degrees"),
        ),
        (
            "env start/goal in degrees on unlimited joints",
            arm_case(unlimited, {"start": [10.0, 20.0], "goal": [45.0, 90.0]}, speed_limit=1.0),
            ("reference start", "radians", "shoulder"),
        ),
    ]


def _human():
    def run():
        env = make_env(render_mode="human")
        env.reset(seed=0)
        env.render()

    return run


def _child(thunk, names) -> dict:
    try:
        thunk()
    except Accepted as exc:
        return {"outcome": "silent", "message": str(exc)}
    except Rejected as exc:
        return _judge("rejected", str(exc), names)
    except ValueError as exc:
        return _judge("ValueError", str(exc), names)
    except BaseException as exc:  # noqa: BLE001 - every other exception is the finding
        return {"outcome": "unclear", "message": f"{type(exc).__name__}: {str(exc)[:300]}"}
    return {"outcome": "silent", "message": ""}


def _judge(kind: str, message: str, names) -> dict:
    missing = [n for n in names if n.lower() not in message.lower()]
    if missing or not message:
        return {"outcome": "unclear", "message": f"{kind} without {missing}: {message[:300]}"}
    return {"outcome": "clear", "message": message[:300]}


def run_case(thunk, names, timeout_s: float = 300.0) -> dict:
    """The outcome of one case, from a forked child (a crash there is a finding, not our end)."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(read)
        try:
            with open(os.devnull, "w") as null, contextlib.redirect_stderr(null):
                result = _child(thunk, names)
            os.write(write, json.dumps(result).encode())
        finally:
            os._exit(0)
    os.close(write)
    chunks = []
    with os.fdopen(read, "rb") as fh:
        chunks.append(fh.read())
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        return {"outcome": "crash", "message": f"killed by {signal.Signals(os.WTERMSIG(status)).name}"}
    body = b"".join(chunks)
    return json.loads(body) if body else {"outcome": "crash", "message": "no result"}


def run_battery(select=None, verbose: bool = False, every: int = 1) -> dict:
    import ppc_gym  # noqa: F401  (imports before the forks: each child starts warm)
    import ppc_gym.cli  # noqa: F401

    counts = {"clear": 0, "unclear": 0, "silent": 0, "crash": 0}
    findings = []
    for name, thunk, names in cases()[::every]:
        if select and select not in name:
            continue
        result = run_case(thunk, names)
        counts[result["outcome"]] += 1
        if result["outcome"] != "clear" or verbose:
            findings.append(f"{result['outcome']:>8}  {name}: {result['message']}")
    return {"counts": counts, "findings": findings}


if __name__ == "__main__":
    words = [a for a in sys.argv[1:] if not a.startswith("-")]
    report = run_battery(words[0] if words else None, verbose="-v" in sys.argv)
    print("\n".join(report["findings"]))
    print(json.dumps(report["counts"]))
