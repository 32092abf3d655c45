"""Ctrl-C (SIGINT) and SIGTERM at random moments of each long command (issue 27, item 1).

Each try starts the command, waits until it has begun (it holds its --out, or the oracle printed its
first line), sleeps a seeded random delay and sends the signal. It must then exit 130 (SIGINT) or 143
(SIGTERM) with one line and no traceback, or 0 if it had already finished, and leave its folder or cache
entry complete or absent, never one that reads as complete. The default suite runs two tries on a short
`compare-tuners` and the pool's own check; `pytest -m slow` draws the moments over a whole uninterrupted
run of `compare-tuners`, `tune`, `oracle` and `train-rl` (two per signal and command). A signal while the
command is still importing (before `main` has its handlers) is tried in the default suite too."""

import csv
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ppc_gym.atomic import is_leftover, lock_path
from ppc_gym.results import check_run, run_folders

CLI = [sys.executable, "-m", "ppc_gym.cli"]
SIGNALS = (signal.SIGINT, signal.SIGTERM)
LAST_LINE = {signal.SIGINT: "ppc-gym: interrupted", signal.SIGTERM: "ppc-gym: terminated (SIGTERM)"}
TRIES = 2  # per signal and command, in the slow tests
COMPARE_TUNERS = [
    "compare-tuners",
    "case1",
    "--tuners",
    "paper,optuna",
    "--seeds",
    "0",
    "--budget",
    "100",
    "--variants",
    "ideal",
    "--held-out",
    "2.2",
    "--no-figures",
]


def _holding(out: Path):
    owner = lock_path(out).with_name(lock_path(out).name + ".pid")
    return owner.exists


def _printed(log: Path):
    return lambda: log.exists() and log.stat().st_size > 0


def _launch(argv, logs: Path, env=None) -> subprocess.Popen:
    logs.mkdir(parents=True, exist_ok=True)
    with open(logs / "stdout", "wb") as out, open(logs / "stderr", "wb") as err:
        return subprocess.Popen(
            [*CLI, *argv], stdout=out, stderr=err, env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        )


def _wait_begun(proc: subprocess.Popen, begun, timeout_s: float = 180.0) -> float:
    """Wait until the command has begun (or ended); the time it began."""
    deadline = time.monotonic() + timeout_s
    while not begun() and proc.poll() is None:
        assert time.monotonic() < deadline, f"the command did not begin within {timeout_s} s"
        time.sleep(0.01)
    return time.monotonic()


def _span(argv, logs: Path, begun, env=None) -> float:
    """Seconds from an uninterrupted command's beginning to its end (it must exit 0)."""
    proc = _launch(argv, logs, env)
    start = _wait_begun(proc, begun)
    assert proc.wait(timeout=600) == 0, (logs / "stderr").read_text()[-3000:]
    return time.monotonic() - start


def _try(argv, sig, delay: float, logs: Path, begun, env=None) -> int:
    """One fault: `sig` `delay` seconds after the command began. Checks the exit status and stderr;
    returns the status (0: it had finished before the signal)."""
    proc = _launch(argv, logs, env)
    start = _wait_begun(proc, begun)
    while proc.poll() is None and time.monotonic() - start < delay:
        time.sleep(0.005)
    sent = proc.poll() is None
    if sent:
        proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=120)  # promptly: a pool's runs under way are not awaited
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"{signal.Signals(sig).name} {delay:.2f} s in: still running 120 s later")
    err = (logs / "stderr").read_text()
    what = (
        f"{' '.join(argv[:2])}: {signal.Signals(sig).name} {delay:.2f} s in{'' if sent else ' (had ended)'}, exit {rc}"
    )
    print(what)
    assert "Traceback" not in err, f"{what}\n{err[-3000:]}"
    if rc == 0:
        return 0  # finished first (or the signal came after its last write): the caller checks it is complete
    if rc == -sig and "ppc-gym: interrupted" not in err and "ppc-gym: terminated" not in err:
        # the last milliseconds of Python's finalization, where it has reset the handlers to the defaults:
        # only a command that had finished gets there, so its output must be complete (as for 0)
        return 0
    assert sent and rc == 128 + sig, f"{what}\n{err[-3000:]}"
    lines = err.strip().splitlines()
    assert lines and lines[-1].startswith(LAST_LINE[sig]), f"{what}\n{err[-1000:]}"
    assert sum(line.startswith("ppc-gym:") for line in lines) == 1, f"{what}\n{err[-1000:]}"
    return rc


def _no_leftovers(root: Path) -> None:
    """No temporary sibling, lock or half-written file is left below root (a SIGINT or SIGTERM removes them)."""
    if root.exists():
        found = [p for p in root.rglob("*") if is_leftover(p)]
        assert not found, found


def _runs_whole(root: Path) -> int:
    """Every visible run folder below root is complete (check_run); a summary.csv lists complete ones only."""
    if not root.exists():
        return 0
    holders = [p.parent for p in root.rglob("results.json") if not any(is_leftover(q) for q in p.parts)]
    for run in holders:
        check_run(run)
    assert len(run_folders(root)) == len(holders)
    summary = root / "summary.csv"
    if summary.exists():
        with open(summary) as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all((Path(r["run_dir"]) / "results.json").exists() for r in rows)
    return len(holders)


# ----- what each command leaves -----------------------------------------------------------------------
def _check_compare_tuners(out: Path, rc: int) -> None:
    """All of it or nothing: the comparison is written into a hidden sibling and renamed whole."""
    _no_leftovers(out.parent)
    assert sorted(os.listdir(out.parent)) == ([out.name] if out.exists() else [])
    if not out.exists():
        assert rc != 0
        return  # (a signal after the rename, as the command ends, leaves it whole: checked below)
    for name in ("leaderboard.csv", "leaderboard.md", "per_seed.csv", "settings.json"):
        assert (out / name).is_file(), name
    assert _runs_whole(out / "runs") == 2 * 3  # 2 tuners x 1 variant x 3 payloads
    from ppc_gym.comparison import leaderboard_from_folder

    assert len(leaderboard_from_folder(out)) >= 2


def _check_tune(out: Path, rc: int) -> None:
    """The study (optuna.db) stays, to be resumed; best_gains.yaml, if written, is whole; evaluation/ holds
    complete run folders only, and its summary.csv once the command finished."""
    from ppc_gym.control.gain_sets import load_gain_set

    _no_leftovers(out.parent)
    assert not lock_path(out).exists()
    if (out / "best_gains.yaml").exists():
        load_gain_set(out / "best_gains.yaml")
    _runs_whole(out / "evaluation")
    if rc == 0:
        assert (out / "tuning_curve.png").read_bytes()[-8:-4] == b"IEND"
        assert (out / "evaluation" / "summary.csv").is_file()
        assert _runs_whole(out / "evaluation") >= 4


def _check_oracle(cache: Path, rc: int) -> None:
    """Every oracle cache entry present is whole (key, summary, tau_cmd; one is written only as the
    command ends); none is left half-written."""
    entries = sorted((cache / "oracle").glob("*.json")) if (cache / "oracle").exists() else []
    _no_leftovers(cache)
    for path in entries:
        entry = json.loads(path.read_text())
        assert entry["key"] and entry["summary"]["payload_kg"] == 2.2 and entry["tau_cmd"], path
    if rc == 0:
        assert entries


def _check_train_rl(out: Path, rc: int) -> None:
    """Every seed trained (summary.json, seed0/) or no folder; evaluation/ holds complete runs only, and
    its summary.csv once the command finished."""
    _no_leftovers(out.parent)
    if not out.exists():
        assert rc != 0
        return
    assert json.loads((out / "summary.json").read_text())["episodes"]
    assert (out / "seed0" / "best_model.zip").is_file() and (out / "seed0" / "training.json").is_file()
    _runs_whole(out / "evaluation")
    if rc == 0:
        assert (out / "evaluation" / "summary.csv").is_file()


def _moments(name: str, span: float):
    """(signal, delay) for TRIES tries per signal, the delays drawn over the whole span (and a little past it)."""
    rng = random.Random(f"issue27-{name}")
    return [(sig, rng.uniform(0.0, 1.05 * span)) for _ in range(TRIES) for sig in SIGNALS]


def _faults(tmp_path: Path, name: str, argv, out_flag: bool, check, env=None, begun_on=None) -> list[int]:
    """An uninterrupted reference run (its span), then TRIES faults per signal at random moments of it."""

    def case(i: int):
        where = tmp_path / f"try{i}"
        out = where / "w" / "out"
        args = [*argv, "--out", str(out)] if out_flag else list(argv)
        begun = _holding(out) if begun_on is None else _printed(where / "logs" / "stdout")
        return where, out, args, begun

    where, out, args, begun = case(0)
    span = _span(args, where / "logs", begun, env)
    check(out if out_flag else env_cache(env), 0)
    codes = []
    for i, (sig, delay) in enumerate(_moments(name, span), start=1):
        where, out, args, begun = case(i)
        if env is not None:
            env = _fresh_cache(tmp_path / f"cache{i}")
        rc = _try(args, sig, delay, where / "logs", begun, env)
        check(out if out_flag else env_cache(env), rc)
        codes.append(rc)
    print(f"{name}: span {span:.1f} s, exits {codes}")
    return codes


def env_cache(env) -> Path:
    return Path(env["PPC_GYM_CACHE"])


def _fresh_cache(cache: Path) -> dict:
    """A cache folder holding the user's planning entries (so that only the oracle's own entry is computed)."""
    from ppc_gym.planning.pipeline import cache_dir

    cache.mkdir(parents=True)
    source = cache_dir()
    if source.is_dir():
        for f in source.iterdir():
            if f.is_file() and not f.name.endswith(".lock"):
                shutil.copy2(f, cache / f.name)
    return {"PPC_GYM_CACHE": str(cache)}


# ----- the default suite ------------------------------------------------------------------------------
def test_an_interrupted_pool_cancels_its_pending_runs_and_ends_its_workers():
    """comparison._pool: a KeyboardInterrupt does not wait for the runs under way (60 s sleeps here)."""
    from ppc_gym.comparison import _pool

    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with _pool(2) as pool:
            futures = [pool.submit(time.sleep, 60) for _ in range(6)]
            time.sleep(0.5)
            workers = list(pool._processes.values())
            raise KeyboardInterrupt
    assert time.monotonic() - start < 20
    assert workers and not any(w.is_alive() for w in workers)
    assert all(f.done() for f in futures) and futures[-1].cancelled()  # the last never reached a worker
    with _pool(2) as pool:  # otherwise as before: every result, in order
        assert list(pool.map(abs, [-1, -2, -3])) == [1, 2, 3]


def test_compare_tuners_interrupted_at_random_moments_exits_in_one_line_and_leaves_all_or_nothing(tmp_path):
    """One SIGINT and one SIGTERM at a seeded random moment of a short compare-tuners (while it tunes,
    evaluates in its process pool or writes the leaderboard)."""
    rng = random.Random(27)
    for i, sig in enumerate(SIGNALS):
        out = tmp_path / f"try{i}" / "w" / "out"
        rc = _try([*COMPARE_TUNERS, "--out", str(out)], sig, rng.uniform(0.0, 6.0), out.parents[1], _holding(out))
        _check_compare_tuners(out, rc)


LATE = """
import atexit, sys, time
from ppc_gym.cli import main
atexit.register(time.sleep, 30)  # a slow exit, as a library's atexit handler or finalizer may make it
sys.argv = ["ppc-gym", "run", "no-such-task"]
sys.exit(main())
"""


@pytest.mark.parametrize("sig", SIGNALS)
def test_a_signal_while_the_program_exits_ends_it_at_once_in_one_line(tmp_path, sig):
    """After the command (here a clear error, exit 2), while the interpreter exits: 130 / 143 at once,
    one more line, no traceback (Python's defaults: killed by the signal, or a traceback)."""
    proc = subprocess.Popen([sys.executable, "-c", LATE], stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline()
    assert line.startswith("ppc-gym: error:"), line
    time.sleep(0.3)
    proc.send_signal(sig)
    err = proc.communicate(timeout=20)[1]
    assert proc.returncode == 128 + sig, err
    assert err.strip().splitlines() == [f"{LAST_LINE[sig]} as it exited; the command had finished"], err


STARTING = ["run", "case1", "--help"]  # imports all of ppc_gym.cli (numpy, mujoco, gymnasium, optuna), then prints


@pytest.fixture(scope="module")
def import_window() -> float:
    """Seconds a fresh interpreter spends importing ppc_gym.cli, timed inside it (its start-up excluded)."""
    code = "import time; t = time.perf_counter(); import ppc_gym.cli; print(time.perf_counter() - t)"
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)


def _launcher(how: str) -> list[str]:
    if how == "-m":
        return CLI
    script = shutil.which("ppc-gym", path=os.path.dirname(sys.executable))  # the console script, as a user runs it
    if script is None:
        pytest.skip("the ppc-gym console script is not installed beside this interpreter")
    return [script]


@pytest.mark.parametrize("how", ["ppc-gym", "-m"])
@pytest.mark.parametrize("sig", SIGNALS)
def test_a_signal_while_the_command_imports_exits_in_one_line(import_window, sig, how):
    """SIGINT / SIGTERM at seeded moments (15-85 %) of the import of ppc_gym.cli, before `main` has
    installed its handlers: 130 / 143, one line, no traceback (Python's defaults: a KeyboardInterrupt
    traceback, or death by SIGTERM with no line). ppc_gym._startup holds them from ppc_gym's first line."""
    rng = random.Random(f"issue27-starting-{int(sig)}-{how}")
    landed = []
    for delay in (rng.uniform(low, low + 0.35) * import_window for low in (0.15, 0.5)):  # one in each half
        proc = subprocess.Popen([*_launcher(how), *STARTING], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        time.sleep(delay)
        proc.send_signal(sig)
        err = proc.communicate(timeout=60)[1].decode()
        what = (
            f"{how} {signal.Signals(sig).name} {delay:.2f} s in (import {import_window:.2f} s), exit {proc.returncode}"
        )
        print(what)
        assert "Traceback" not in err, f"{what}\n{err[-3000:]}"
        assert proc.returncode == 128 + sig, f"{what}\n{err[-3000:]}"
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(LAST_LINE[sig]), f"{what}\n{err[-1000:]}"
        landed.append(lines[0].endswith("while starting; nothing was written"))
    assert any(landed), "no signal landed while the command was starting: the import was faster than measured"


def test_only_the_cli_process_gets_the_start_up_handlers():
    """ppc_gym._startup acts for the console script and `python -m ppc_gym.cli` alone: never on a library
    import (this process imported ppc_gym), `python -m` of another module, or a multiprocessing spawn child
    (which holds its parent's sys.argv)."""
    from ppc_gym import _startup

    py = sys.executable
    assert _startup.is_cli(["/venv/bin/ppc-gym", "run"], [py, "/venv/bin/ppc-gym", "run"])
    assert _startup.is_cli(["ppc-gym"], [py, "-X", "importtime", "ppc-gym"])
    assert _startup.is_cli(["-m", "run", "-m"], [py, "-m", "ppc_gym.cli", "run", "-m"])
    assert _startup.is_cli(["-m"], [py, "-mppc_gym.cli.__main__"])
    assert not _startup.is_cli(["-m", "tests"], [py, "-m", "pytest", "tests"])
    assert not _startup.is_cli(["-c", "run"], [py, "-c", "import ppc_gym", "run"])
    assert not _startup.is_cli(["/x/script.py"], [py, "/x/script.py"])
    assert not _startup.is_cli([""], [py])
    spawn = [py, "-c", "from multiprocessing.spawn import spawn_main; spawn_main()", "--multiprocessing-fork"]
    assert not _startup.is_cli(["/venv/bin/ppc-gym", "tune", "case1"], spawn)
    assert all(signal.getsignal(sig) is not _startup._leave for sig in SIGNALS)


# ----- pytest -m slow ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_compare_tuners_at_random_moments_of_a_whole_run(tmp_path):
    _faults(tmp_path, "compare-tuners", COMPARE_TUNERS, True, _check_compare_tuners)


@pytest.mark.slow
def test_tune_at_random_moments_of_a_whole_run(tmp_path):
    _faults(tmp_path, "tune", ["tune", "case1", "--trials", "6"], True, _check_tune)


@pytest.mark.slow
def test_oracle_at_random_moments_of_a_whole_run(tmp_path):
    pytest.importorskip("casadi")
    argv = ["oracle", "case1", "--payload", "2.2", "--t-end", "0.2"]
    _faults(tmp_path, "oracle", argv, False, _check_oracle, env=_fresh_cache(tmp_path / "cache0"), begun_on="stdout")


@pytest.mark.slow
def test_train_rl_at_random_moments_of_a_whole_run(tmp_path):
    pytest.importorskip("stable_baselines3")
    argv = ["train-rl", "--seeds", "0", "--sim-budget", "50"]
    _faults(tmp_path, "train-rl", argv, True, _check_train_rl)
