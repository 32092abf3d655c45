"""Nothing half-written, nothing crashes, every bad input named (issue 13): atomic run folders,
a planning cache that heals, inputs checked at the edge (property-based, hypothesis), and
faults injected into `ppc-gym run`, `compare` and a cache fill (SIGINT/SIGTERM/SIGKILL)."""

from __future__ import annotations

import csv
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ppc_gym.atomic import atomic_dir, is_leftover, write_text
from ppc_gym.cli import main
from ppc_gym.results import IncompleteRun, read_run, recompute, run_folders

HERE = Path(__file__).resolve().parent
ARM = HERE / "assets" / "three_link_arm.xml"
PLAN = {
    "start": [0.3, 0.3, 0.2],
    "goal": [-0.8, -0.5, -0.3],
    "planner": {"algorithm": "rrtconnect", "time_limit_s": 5.0},
    "bounds": {"samples": 200, "configurations": 1, "certify_points": 8, "certify_samples": 8},
}
T = np.linspace(0.0, 2.0, 41)
ARM_KWARGS = {
    "model_xml": str(ARM),
    "w1": 0.05,
    "duration_s": 0.2,
    "reference": {
        "t": T,
        "q_d": np.stack([0.4 * np.sin(np.pi * T / 2), -0.5 * np.sin(np.pi * T / 2), 0.3 * np.sin(np.pi * T)], axis=1),
    },
}
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
PROPERTY = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)


def strict_json(path: Path) -> dict:
    """results.json read so that NaN or Infinity in it is an error (Python's json accepts them)."""

    def refuse(token):
        raise AssertionError(f"{path} holds {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


# ----- a task small enough to run in a subprocess in a second -------------------------------------
@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A 0.4 s sinusoid task on the 3-link test arm, with PPC and PID gain sets of its own."""
    d = tmp_path_factory.mktemp("tiny")
    ppc = write_text(d / "ppc3.yaml", "controller: ppc\nt_u: 0.1\nw2: 6.0\na: 2.0\nc: 20.0\n")
    pid = write_text(d / "pid3.yaml", "controller: pid\nP: 200\nI: 0\nD: 10\n")
    task = {
        "id": "TinyArmPPC-v0",
        "model": str(ARM),
        "joints": ["shoulder", "elbow", "wrist"],
        "duration_s": 0.4,
        "reference": {"kind": "sinusoid", "amplitude": [0.3, 0.2, 0.1], "period_s": 2.0, "offset": 0.0},
        "w1": [0.05, 0.05, 0.05],
        "gains": {"ppc": str(ppc), "pid": str(pid)},
    }
    return write_text(d / "tiny.yaml", json.dumps(task))


def assert_complete(run: Path, figures=("errors.png", "tracking.png")) -> None:
    """A complete run folder: results.json equals the metrics recomputed from trace.npz."""
    saved = strict_json(run / "results.json")
    fresh = recompute(run)
    assert {k: saved[k] for k in fresh} == fresh, run
    for name in figures:
        assert (run / name).read_bytes()[-8:-4] == b"IEND", f"{run / name} is not a whole PNG"


def assert_no_half_written(root: Path) -> int:
    """Every folder with a visible name below root is complete (leftovers are hidden, ignored);
    a summary.csv lists complete runs only, one row per joint. Returns the complete folders."""
    if not root.exists():
        return 0
    runs = [p for p in root.rglob("*") if p.is_dir() and not any(is_leftover(q) for q in p.relative_to(root).parts)]
    for run in runs:
        assert (run / "results.json").exists(), f"{run} is visible but incomplete: {sorted(os.listdir(run))}"
        assert_complete(run, figures=())
    summary = root / "summary.csv"
    if summary.exists():
        with open(summary) as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all((Path(r["run_dir"]) / "results.json").exists() for r in rows)
        assert len(rows) == 3 * len({r["run_dir"] for r in rows})
    return len(runs)


# ----- atomic folders --------------------------------------------------------------------------------
def test_a_failed_write_leaves_the_old_folder_or_nothing(tmp_path):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError), atomic_dir(out) as tmp:
        write_text(tmp / "results.json", "{}")
        raise RuntimeError("simulated crash")
    assert not out.exists() and not list(tmp_path.iterdir())
    with atomic_dir(out) as tmp:
        write_text(tmp / "a.txt", "old")
    with pytest.raises(KeyboardInterrupt), atomic_dir(out) as tmp:
        write_text(tmp / "a.txt", "new")
        raise KeyboardInterrupt
    assert (out / "a.txt").read_text() == "old" and sorted(os.listdir(tmp_path)) == ["run"]


def test_incomplete_folders_are_named_and_skipped(tmp_path, tiny):
    assert main(["run", str(tiny), "--out", str(tmp_path / "ok")]) == 0
    assert_complete(tmp_path / "ok")
    (tmp_path / "no_results").mkdir()
    (tmp_path / "no_results" / "trace.npz").write_bytes(b"PK\x03\x04 truncated")
    (tmp_path / ".ok.tmp-x1").mkdir()  # what SIGKILL mid-write leaves
    (tmp_path / ".ok.tmp-x1" / "results.json").write_text("{}")
    tampered = tmp_path / "tampered"
    tampered.mkdir()
    for name in ("results.json", "trace.npz"):
        (tampered / name).write_bytes((tmp_path / "ok" / name).read_bytes())
    with open(tampered / "trace.npz", "r+b") as fh:
        fh.seek(200)
        fh.write(b"\x00" * 16)
    assert run_folders(tmp_path) == [tmp_path / "ok"]
    with pytest.raises(IncompleteRun, match="no_results.*no results.json"):
        recompute(tmp_path / "no_results")
    with pytest.raises(IncompleteRun, match="tampered.*checksum"):
        read_run(tampered)


def test_output_paths_are_checked_before_any_simulation(tmp_path, tiny, capsys, monkeypatch):
    import ppc_gym.experiment

    a_file = write_text(tmp_path / "f", "x")
    with monkeypatch.context() as mp:
        mp.setattr(ppc_gym.experiment, "rollout", lambda *a, **k: pytest.fail("simulated before checking --out"))
        for out, message in ((a_file, "existing file"), (a_file / "sub", "is a file")):
            assert main(["run", str(tiny), "--out", str(out)]) == 2
            assert message in capsys.readouterr().err
    (tmp_path / "left").mkdir()
    (tmp_path / "left" / ".r.tmp-abc").mkdir()  # only leftovers: reused without --overwrite
    assert main(["run", str(tiny), "--out", str(tmp_path / "left")]) == 0


# ----- the planning cache ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def planned_once(tmp_path_factory):
    """A planned 3-link task and its cache entry, planned once for the module."""
    from ppc_gym.envs.generic import generic_task
    from ppc_gym.planning import pipeline

    cache = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PPC_GYM_CACHE", str(cache))
        task = generic_task(ARM, PLAN, speed_limit=2.0)
        return task, pipeline.plan_task(task, 1e-3), cache


@pytest.fixture()
def planned(planned_once, tmp_path, monkeypatch):
    """The entry copied into a private cache, and a counter of rebuilds (which return the plan)."""
    import shutil

    from ppc_gym.planning import pipeline

    task, first, base = planned_once
    shutil.copytree(base, tmp_path / "cache")
    monkeypatch.setenv("PPC_GYM_CACHE", str(tmp_path / "cache"))
    calls = []
    monkeypatch.setattr(pipeline, "compute", lambda *args, **kwargs: calls.append(1) or first)
    entry = next((tmp_path / "cache").glob("*.npz")).with_suffix("")
    return task, first, entry, calls


def _truncate(p):
    p.write_bytes(p.read_bytes()[:100])


def _w1_times_ten(p):  # a valid file with other numbers
    with np.load(p) as a:
        arrays = {k: a[k] for k in a.files}
    np.savez_compressed(p, **{**arrays, "w1": arrays["w1"] * 10})


def _empty_folder(p):
    p.unlink()
    p.mkdir()


def _stale(p):
    entry = json.loads(p.read_text())
    p.write_text(json.dumps({**entry, "package_version": "0.0.1"}))


@pytest.mark.parametrize(
    "suffix, damage, reason",
    [
        (".npz", _truncate, "checksum"),
        (".npz", lambda p: p.write_bytes(os.urandom(5000)), "checksum"),
        (".npz", _w1_times_ten, "checksum"),
        (".npz", Path.unlink, "missing"),
        (".json", lambda p: p.write_bytes(os.urandom(300)), "unreadable"),
        (".json", _stale, "stale"),
        (".json", lambda p: p.write_text("[1, 2]"), "stale"),
        (".json", Path.unlink, "missing"),
        (".npz", _empty_folder, "folder"),
        (".json", _empty_folder, "folder"),
    ],
)
def test_a_damaged_cache_entry_is_reported_with_its_path_and_rebuilt(planned, suffix, damage, reason):
    from ppc_gym.planning.pipeline import CacheWarning, plan_task

    task, first, entry, calls = planned
    damage(entry.with_suffix(suffix))
    with pytest.warns(CacheWarning, match=f"{entry.name}.*{reason}.*rebuilding"):
        again = plan_task(task, 1e-3)
    assert len(calls) == 1
    np.testing.assert_array_equal(again["w1"], first["w1"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)  # healed: read without a warning, nothing recomputed
        np.testing.assert_array_equal(plan_task(task, 1e-3)["reference"].q, first["reference"].q)
    assert len(calls) == 1


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_a_cache_entry_replaced_by_a_folder_of_files_is_a_clear_error_naming_it(planned, suffix):
    """A folder with files in it is nobody's cache entry: it is named, never removed."""
    from ppc_gym.planning.pipeline import plan_task

    task, _, entry, calls = planned
    folder = entry.with_suffix(suffix)
    folder.unlink()
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=f"planning cache entry {re.escape(str(folder))} is a folder"):
        plan_task(task, 1e-3)
    assert (folder / "notes.txt").read_text() == "mine" and not calls


def test_readers_never_see_a_half_rewritten_entry(planned):
    """A writer rewrites the entry (as a worker with a fresh plan would) while a reader loads it:
    every load is whole (a torn one would warn and call compute, which counts)."""
    import threading

    from filelock import FileLock

    from ppc_gym.planning import pipeline

    task, first, entry, calls = planned
    key = entry.name.rsplit("_", 1)[1]
    stop, loads = threading.Event(), []

    def rewrite():
        while not stop.is_set():
            with FileLock(f"{entry}.lock"):
                pipeline._save(entry, key, first)
            time.sleep(0.002)  # let the reader take the lock between rewrites

    writer = threading.Thread(target=rewrite)
    writer.start()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", pipeline.CacheWarning)
            for _ in range(100):
                loads.append(pipeline.plan_task(task, 1e-3)["w1"])
    finally:
        stop.set()
        writer.join()
    assert calls == [] and all(np.array_equal(w, first["w1"]) for w in loads)


def _plan_in_child(cache: str, log: str) -> None:
    from ppc_gym.envs.generic import generic_task
    from ppc_gym.planning import pipeline

    os.environ["PPC_GYM_CACHE"] = cache
    real = pipeline.compute

    def logged(*args, **kwargs):
        with open(log, "a") as fh:
            fh.write("planned\n")
        return real(*args, **kwargs)

    pipeline.compute = logged
    w1 = pipeline.plan_task(generic_task(ARM, PLAN, speed_limit=2.0), 1e-3)["w1"]
    with open(log, "a") as fh:
        fh.write(" ".join(map(repr, w1.tolist())) + "\n")


def test_parallel_workers_plan_a_task_once(tmp_path):
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    log = tmp_path / "log"
    workers = [ctx.Process(target=_plan_in_child, args=(str(tmp_path / "cache"), str(log))) for _ in range(3)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
        assert w.exitcode == 0
    lines = log.read_text().splitlines()
    assert lines.count("planned") == 1 and len(set(lines) - {"planned"}) == 1  # the same w1 in all three


# ----- property-based: actions, env kwargs, gain files, CLI arguments ------------------------------------
@pytest.fixture(scope="module")
def arm_env():
    import gymnasium as gym

    import ppc_gym  # noqa: F401

    env = gym.make("PPCTracking-v0", **ARM_KWARGS)
    env.reset(seed=0)
    return env


ANY_DTYPE = st.sampled_from([np.float64, np.float32, np.int64, np.complex128, np.bool_, "U3", object])
ACTIONS = st.one_of(
    hnp.arrays(np.float64, 9, elements=st.floats(allow_nan=True, allow_infinity=True)),
    hnp.arrays(ANY_DTYPE, hnp.array_shapes(max_dims=2, max_side=10)),
    st.lists(st.one_of(st.floats(), st.integers(-5, 5), st.text(max_size=3), st.none()), max_size=10),
    st.none(),
    st.floats(),
    st.text(max_size=5),
)


@PROPERTY
@given(action=ACTIONS)
def test_any_action_is_used_or_rejected_by_name_and_the_env_stays_usable(arm_env, action):
    env = arm_env.unwrapped
    try:
        obs, reward, terminated, truncated, info = env.step(action)
    except ValueError as exc:
        assert "action" in str(exc)
    else:
        assert np.all(np.isfinite(obs)) and np.isfinite(reward) and env.observation_space.contains(obs)
        if terminated or truncated:
            env.reset(seed=0)
    obs, *_ = env.step(np.zeros(9))  # a rejected action changed nothing
    assert np.all(np.isfinite(obs))
    env.reset(seed=0)


ODD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-3, 200),
    st.booleans(),
    st.none(),
    st.text(max_size=4),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(-1, 5), max_size=4),
)
KWARGS = (
    "decision_interval",
    "effort_weight",
    "violation_penalty",
    "domain_margin",
    "t_u",
    "halt_limit",
    "payload_kg",
    "payload_range",
    "payload_choices",
    "duration_s",
    "speed_limit",
    "w1",
    "a_range",
    "width",
    "height",
)


@PROPERTY
@given(kwargs=st.dictionaries(st.sampled_from(KWARGS), ODD, min_size=1, max_size=3))
def test_any_env_kwargs_build_a_working_env_or_a_named_error(kwargs):
    import gymnasium as gym

    import ppc_gym  # noqa: F401

    try:
        env = gym.make("PPCTracking-v0", **{**ARM_KWARGS, **kwargs})
    except ValueError as exc:
        assert any(k in str(exc) for k in kwargs), (kwargs, str(exc))
        return
    obs, _ = env.reset(seed=0)
    obs, reward, *_ = env.step(np.zeros(9))
    assert np.all(np.isfinite(obs)) and np.isfinite(reward), kwargs


GAIN_VALUE = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 50),
    st.booleans(),
    st.text(max_size=3),
    st.lists(st.floats(allow_nan=True), min_size=1, max_size=8),
    st.none(),
)


@PROPERTY
@given(
    values=st.fixed_dictionaries({k: GAIN_VALUE for k in ("a", "c", "w2", "t_u")}),
    drop=st.sets(st.sampled_from(["a", "c", "w2", "t_u"]), max_size=2),
)
def test_any_gain_file_gives_finite_gains_or_an_error_naming_the_file_or_key(tmp_path, values, drop):
    import yaml

    from ppc_gym.control.gain_sets import build_controller, load_gain_set

    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump({"controller": "ppc", **{k: v for k, v in values.items() if k not in drop}}))
    try:
        ctrl = build_controller(load_gain_set(path), 7, [0.05] * 7, 1e-3)
    except ValueError as exc:
        assert "g.yaml" in str(exc) or "gain set g" in str(exc), str(exc)
        return
    params = ctrl.params()
    assert all(np.all(np.isfinite(np.asarray(params[k], dtype=float))) for k in ("a", "c", "w2", "t_u")), params


FLAG_TEXT = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "-1", "0", "0.5", "1e400", "abc", "", "1,2", "3"]),
    st.text(alphabet="0123456789.-e,naif", max_size=6),
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    flags=st.dictionaries(st.sampled_from(["--payload", "--q-noise", "--dq-noise", "--seed"]), FLAG_TEXT, max_size=3)
)
def test_any_run_flags_run_or_exit_2_with_a_message(tmp_path_factory, tiny, capsys, flags):
    out = tmp_path_factory.mktemp("cli") / "r"
    argv = ["run", str(tiny), "--out", str(out)] + [x for k, v in flags.items() for x in (k, v)]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage error
        code = exc.code
    err = capsys.readouterr().err
    if code == 0:
        assert_complete(out)
        assert all(np.isfinite(v) for v in strict_json(out / "results.json")["rmste"])
    else:
        assert code == 2 and "error:" in err and "Traceback" not in err, (argv, err)
        assert not out.exists()


def test_the_bad_input_battery_has_no_crash_no_silent_acceptance_and_no_unclear_error():
    """A sample of tests/battery.py (every third case; `pytest -m slow` runs them all)."""
    import battery

    report = battery.run_battery(every=3)
    print("battery sample:", report["counts"])
    assert report["counts"]["clear"] > 40
    assert report["findings"] == []


@pytest.mark.slow
def test_the_whole_bad_input_battery():
    import battery

    report = battery.run_battery()
    print("battery:", report["counts"])
    assert report["findings"] == []


# ----- issue 27, round three (docs/reliability.md, "Round three") ----------------------------------------
def _round_three():
    import battery

    return {name: (thunk, names) for name, thunk, names in battery.round_three_cases()}


@pytest.mark.parametrize("name", list(_round_three()))
def test_round_three_inputs_get_one_clear_error_naming_argument_and_value(name):
    """Each of these was accepted silently or failed deep inside (a traceback, a bare IndexError)."""
    import battery

    thunk, names = _round_three()[name]
    result = battery.run_case(thunk, names)
    assert result["outcome"] == "clear", result


# ----- issue 24, any arm round two (docs/arms.md, "What PPCTracking-v0 accepts") ---------------------------
def _any_arm():
    import battery

    return {name: (thunk, names) for name, thunk, names in battery.any_arm_cases()}


@pytest.mark.parametrize("name", list(_any_arm()))
def test_any_arm_inputs_get_one_clear_error_naming_argument_and_value(name):
    """Each of these was accepted silently (8) or failed deep inside (a TypeError, an IndexError)."""
    import battery

    thunk, names = _any_arm()[name]
    result = battery.run_case(thunk, names)
    assert result["outcome"] == "clear", result


def test_payload_choices_may_be_a_numpy_array():
    import gymnasium as gym

    env = gym.make("BaxterFreeSinePPC-v0", payload_choices=np.array([0.0, 1.8]), duration_s=0.2)
    assert env.unwrapped.payload_choices == (0.0, 1.8)
    assert all(type(p) is float for p in env.unwrapped.payload_choices)
    env.reset(seed=0)
    assert env.unwrapped.plant.payload_kg in (0.0, 1.8)


def test_make_ppc_vec_env_takes_workers_none_as_the_default():
    from ppc_gym.envs.vector import make_ppc_vec_env

    venv = make_ppc_vec_env("PPCTracking-v0", 2, workers=None, env_kwargs=ARM_KWARGS)
    try:
        assert venv.workers == 1
    finally:
        venv.close()


WORKER_ERROR = """
import sys
import numpy as np
sys.path.insert(0, {tests!r})
import battery

def make():
    return battery.make_env()

if __name__ == "__main__":
    kind, bad = sys.argv[1], int(sys.argv[2])
    if kind == "rl":  # the trainer's envs, as train-rl makes them (SB3 SubprocVecEnv, forkserver)
        from ppc_gym.tuning.rl import load_rl_config, make_vec_env

        envs = make_vec_env({{**load_rl_config("ppo_lag_case1"), "n_envs": 2}}, seed=0)
    elif kind == "fork":  # forked workers hold each other's pipe ends: SB3's parent waited forever
        from ppc_gym.envs.vector import SubprocVecEnv

        envs = SubprocVecEnv([make, make], start_method="fork")
    else:
        from gymnasium.vector import AsyncVectorEnv

        envs = AsyncVectorEnv([make, make], context="forkserver")
    envs.reset()
    action = np.zeros((2, envs.action_space.shape[-1]))
    action[bad] = np.nan
    try:
        envs.step(action)
    except ValueError as exc:
        print("parent got:", exc)
    envs.close()
    print("closed")
"""


@pytest.mark.parametrize("kind, bad", [("rl", 1), ("fork", 1), ("fork", 0), ("async", 1)])
def test_an_env_error_in_a_worker_process_reaches_the_parent(tmp_path, kind, bad):
    """A NaN action in one env worker: the parent raises the env's own ValueError (SB3's worker let
    it end the process, and the parent then waited forever or got a bare EOFError), and closes."""
    script = tmp_path / "worker_error.py"
    script.write_text(WORKER_ERROR.format(tests=str(HERE)))
    try:
        done = subprocess.run(
            [sys.executable, str(script), kind, str(bad)], capture_output=True, text=True, timeout=240
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{kind}: the parent blocked (no answer within 240 s)")
    out = done.stdout
    assert "parent got:" in out and "action entries" in out and "not finite" in out, (out, done.stderr[-2000:])
    assert out.rstrip().endswith("closed"), (out, done.stderr[-2000:])


# ----- fault injection -----------------------------------------------------------------------------------
def _cli(args, env=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "ppc_gym.cli", *args],
        env={**os.environ, **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _kill_at(proc: subprocess.Popen, sig, moment: float | None, writing: Path | None = None) -> int:
    """Send sig after `moment` seconds, or (moment None) once a temporary sibling appears under
    `writing` (the write has begun) plus a random fraction of a second."""
    start = time.perf_counter()
    while proc.poll() is None:
        elapsed = time.perf_counter() - start
        if moment is not None and elapsed >= moment:
            break
        if (
            moment is None
            and writing is not None
            and writing.exists()
            and any(is_leftover(p) for p in writing.rglob(".*"))
        ):
            time.sleep(random.uniform(0.0, 0.3))
            break
        time.sleep(0.005)
    if proc.poll() is None:
        proc.send_signal(sig)
    proc.communicate(timeout=120)
    return proc.returncode


def _fault_trials(slow: bool):
    """(signal, moment as a fraction of an uninterrupted run, rerun?): each signal once while the
    results are being written; when slow, also 4 random moments per signal, each followed by a rerun.
    Fast, only the SIGKILL trial is rerun (the others' reruns are the same command)."""
    rng = random.Random(13)
    trials = [(sig, None, slow or sig == signal.SIGKILL) for sig in SIGNALS]
    return trials + ([(sig, rng.uniform(0.0, 1.0), True) for sig in SIGNALS for _ in range(4)] if slow else [])


def _duration(proc: subprocess.Popen, slow: bool) -> float:
    """Wall time of an uninterrupted command (only the random moments of the slow trials need it)."""
    if not slow:
        return 0.0
    start = time.perf_counter()
    assert proc.wait(120) == 0
    return time.perf_counter() - start


def _fault_run(tmp_path, tiny, slow):
    duration = _duration(_cli(["run", str(tiny), "--out", str(tmp_path / "reference")]) if slow else None, slow)
    outcomes = []
    for i, (sig, fraction, rerun) in enumerate(_fault_trials(slow)):
        out = tmp_path / f"trial{i}" / "run"
        moment = None if fraction is None else fraction * duration
        outcomes.append(_kill_at(_cli(["run", str(tiny), "--out", str(out)]), sig, moment, writing=out.parent))
        if out.exists():
            assert_complete(out)
        assert not out.parent.exists() or all(is_leftover(p) or p == out for p in out.parent.iterdir())
        if rerun:
            again = ["run", str(tiny), "--out", str(out)] + (["--overwrite"] if out.exists() else [])
            assert _cli(again).wait(120) == 0
            assert_complete(out)
    print("run: exit codes of the interrupted runs", outcomes)


def _fault_compare(tmp_path, tiny, slow):
    args = ["compare", str(tiny), "--controllers", "ppc,pid"]
    duration = _duration(_cli(args + ["--out", str(tmp_path / "reference")]) if slow else None, slow)
    for i, (sig, fraction, rerun) in enumerate(_fault_trials(slow)):
        out = tmp_path / f"cmp{i}"
        moment = None if fraction is None else fraction * duration
        code = _kill_at(_cli(args + ["--out", str(out)]), sig, moment, writing=out)
        print(f"compare: {signal.Signals(sig).name} -> exit {code}, {assert_no_half_written(out)} complete folders")
        if rerun:
            assert _cli(args + ["--out", str(out), "--overwrite"]).wait(120) == 0
            assert assert_no_half_written(out) == 2 and (out / "summary.csv").exists()


_FILL = (
    "import gymnasium as gym, ppc_gym, sys, json; "
    "gym.make('PPCTracking-v0', model_xml=sys.argv[1], reference=json.loads(sys.argv[2]), speed_limit=2.0)"
)


def _fault_cache(tmp_path, slow):
    from ppc_gym.envs.generic import generic_task
    from ppc_gym.planning import pipeline

    def fill(cache: Path):
        return subprocess.Popen(
            [sys.executable, "-c", _FILL, str(ARM), json.dumps(PLAN)],
            env={**os.environ, "PPC_GYM_CACHE": str(cache)},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    duration = _duration(fill(tmp_path / "reference") if slow else None, slow)
    task = generic_task(ARM, PLAN, speed_limit=2.0)
    os.environ["PPC_GYM_CACHE"] = str(tmp_path / "reference")
    try:
        expected = pipeline.plan_task(task, 1e-3)["w1"]
        for i, (sig, fraction, _) in enumerate(_fault_trials(slow)):
            cache = tmp_path / f"cache{i}"
            moment = None if fraction is None else fraction * duration
            code = _kill_at(fill(cache), sig, moment, writing=cache)
            print(
                f"cache fill: {signal.Signals(sig).name} -> exit {code}, entry files {len(list(cache.glob('*_*.*')))}"
            )
            os.environ["PPC_GYM_CACHE"] = str(cache)
            with warnings.catch_warnings(record=True):  # a torn entry warns and is rebuilt
                warnings.simplefilter("always")
                np.testing.assert_array_equal(pipeline.plan_task(task, 1e-3)["w1"], expected)
            with warnings.catch_warnings():
                warnings.simplefilter("error", pipeline.CacheWarning)  # and then it is whole
                np.testing.assert_array_equal(pipeline.plan_task(task, 1e-3)["w1"], expected)
    finally:
        os.environ.pop("PPC_GYM_CACHE")


def test_killed_runs_leave_complete_folders_or_none(tmp_path, tiny):
    _fault_run(tmp_path, tiny, slow=False)


def test_a_killed_compare_leaves_complete_folders_and_a_rerun_finishes(tmp_path, tiny):
    _fault_compare(tmp_path, tiny, slow=False)


def test_a_killed_cache_fill_heals_on_the_next_use(tmp_path):
    _fault_cache(tmp_path, slow=False)


@pytest.mark.slow
def test_many_faults(tmp_path, tiny):
    _fault_run(tmp_path / "run", tiny, slow=True)
    _fault_compare(tmp_path / "cmp", tiny, slow=True)
    _fault_cache(tmp_path / "cache", slow=True)
