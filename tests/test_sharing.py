"""Runs that share a place (issue 27, items 1, 3 and 4): two commands on one --out, two processes
filling one cache entry, many processes opening one fresh study, and SIGTERM on a long command."""

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ppc_gym.atomic import claim, lock_path
from ppc_gym.cli import main

CLI = [sys.executable, "-m", "ppc_gym.cli"]


def _wait_for(condition, timeout_s: float, what: str, proc=None) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"ended before {what}: {proc.stderr.read().decode()[-2000:]}")
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.02)


def test_a_second_run_on_the_same_out_refuses_at_once_naming_the_first(tmp_path):
    """Two `ppc-gym run` into one fresh --out: the second refuses (one line, the first's pid) while the
    first runs on and leaves its whole folder; before, both printed 'wrote' and one's results were lost."""
    from ppc_gym.results import read_run

    out = tmp_path / "run"
    first = subprocess.Popen([*CLI, "run", "case1", "--controller", "pid", "--out", str(out)], stderr=subprocess.PIPE)
    owner = lock_path(out).with_name(lock_path(out).name + ".pid")
    _wait_for(owner.exists, 120, "the first run's lock", first)
    started = time.monotonic()
    second = subprocess.run(
        [*CLI, "run", "case1", "--controller", "pid", "--out", str(out)], capture_output=True, text=True, timeout=120
    )
    err = second.stderr.strip()
    assert second.returncode == 2 and len(err.splitlines()) == 1, err
    assert f"pid {first.pid}" in err and str(out) in err and "Traceback" not in err, err
    assert first.poll() is None or time.monotonic() - started < 60  # refused at once, not after waiting
    assert first.wait(timeout=300) == 0, first.stderr.read().decode()[-2000:]
    assert read_run(out)[0]["joints"]  # complete: results.json with its trace's checksum
    assert sorted(os.listdir(tmp_path)) == ["run"]  # the lock and its record are gone


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "case1", "--controller", "pid"],
        ["compare", "case1", "--controllers", "pid"],
        ["sweep", "case1", "--controllers", "pid", "--points", "2"],
        ["tune", "case1", "--trials", "1"],
        ["train-rl", "--timesteps", "10"],
        ["compare-tuners", "case1", "--tuners", "paper", "--seeds", "0", "--variants", "ideal", "--held-out", "2.2"],
    ],
    ids=lambda argv: argv[0],
)
def test_every_command_that_writes_a_folder_refuses_one_held_by_another(tmp_path, capsys, argv):
    out = tmp_path / "out"
    with claim(out):  # as another command would hold it
        assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"pid {os.getpid()}" in err and "being written by another process" in err and len(err.splitlines()) == 1
    assert not out.exists() and os.listdir(tmp_path) == []


def _fill_hindsight(cache: str, calls: str, queue) -> None:
    import ppc_gym.hindsight as hindsight
    from ppc_gym.plant.sim import PlantOptions
    from ppc_gym.tasks import load_task

    os.environ["PPC_GYM_CACHE"] = cache

    def slow(task, payload_kg, options, **kwargs):
        with open(calls, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        time.sleep(1.0)  # long enough for the other process to ask for the same entry meanwhile
        return {"worst": 0.5, "gains": {"a_0": 1.0}, "pid": os.getpid()}

    hindsight.best_constant = slow
    queue.put(hindsight.cached_best_constant(load_task("case1"), 2.2, PlantOptions(), budget_sim_s=50.0))


def _fill_oracle(path: str, calls: str, queue) -> None:
    import numpy as np

    import ppc_gym.oracle as oracle

    def compute():
        with open(calls, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        time.sleep(1.0)
        return oracle.Limit(
            lower=0.1,
            upper=0.2,
            solver_value=0.2,
            converged=True,
            status="test",
            iterations=1,
            wall_s=1.0,
            t_u=0.0,
            t_end=0.2,
            payload_kg=float(os.getpid()),  # which process computed it
            joints=["j"],
            upper_per_joint=[0.2],
            predicted_decrease=0.0,
            tau_cmd=np.zeros((2, 1)),
        )

    queue.put(oracle._cached(Path(path), "key-a", compute).summary())


@pytest.mark.parametrize("which", ["hindsight", "oracle"])
def test_two_processes_filling_one_cache_entry_compute_it_once_and_read_the_same(tmp_path, which):
    """The hindsight and oracle caches: a file lock per entry, so that the second process waits for
    the first's entry and reads it (neither a half-written file nor one replaced under a reader)."""
    ctx = multiprocessing.get_context("fork")
    queue, calls = ctx.Queue(), tmp_path / "calls.txt"
    if which == "hindsight":
        target, args = _fill_hindsight, (str(tmp_path / "cache"), str(calls), queue)
    else:
        target, args = _fill_oracle, (str(tmp_path / "oracle" / "entry.json"), str(calls), queue)
    workers = [ctx.Process(target=target, args=args) for _ in range(2)]
    for w in workers:
        w.start()
    rows = [queue.get(timeout=120) for _ in workers]
    for w in workers:
        w.join(timeout=60)
        assert w.exitcode == 0
    assert len(calls.read_text().split()) == 1  # computed once
    assert rows[0] == rows[1]
    entries = list(tmp_path.rglob("*.json"))
    assert len(entries) == 1 and json.loads(entries[0].read_text())  # whole


def _open_fresh_study(url: str, barrier, queue) -> None:
    import optuna

    from ppc_gym.tuning.optuna_tuner import open_storage

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    barrier.wait(timeout=60)
    try:
        study = optuna.create_study(study_name="s", storage=open_storage(url), load_if_exists=True)
        queue.put(("ok", study.study_name))
    except Exception as exc:  # reported, not lost in the child
        queue.put(("failed", f"{type(exc).__name__}: {exc}"))


def test_many_processes_opening_one_fresh_sqlite_study_at_once_all_succeed(tmp_path):
    """Two `tune` on one new SQLite file killed one of them 3 of 5 times (UNIQUE constraint failed:
    alembic_version): the schema is now made under a file lock beside the database."""
    ctx = multiprocessing.get_context("spawn")
    n = 4
    barrier, queue = ctx.Barrier(n), ctx.Queue()
    url = f"sqlite:///{tmp_path / 'fresh' / 'optuna.db'}"
    workers = [ctx.Process(target=_open_fresh_study, args=(url, barrier, queue)) for _ in range(n)]
    for w in workers:
        w.start()
    results = [queue.get(timeout=180) for _ in workers]
    for w in workers:
        w.join(timeout=60)
    assert results == [("ok", "s")] * n, results


def test_sigterm_on_compare_tuners_exits_143_in_one_line_and_leaves_no_complete_folder(tmp_path):
    """SIGTERM a few seconds in (while it tunes): a non-zero status, one line, no traceback, and no
    leaderboard.csv (the folder is written into a hidden sibling, removed on the way out)."""
    out = tmp_path / "tuners"
    proc = subprocess.Popen(
        [
            *CLI,
            "compare-tuners",
            "case1",
            "--tuners",
            "paper,optuna",
            "--seeds",
            "0",
            "--budget",
            "200",
            "--variants",
            "ideal",
            "--held-out",
            "2.2",
            "--out",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    owner = lock_path(out).with_name(lock_path(out).name + ".pid")
    _wait_for(owner.exists, 120, "compare-tuners holding its --out", proc)
    time.sleep(3.0)
    assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=240)[1].decode()
    assert proc.returncode == 143, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert err.strip().splitlines()[-1].startswith("ppc-gym: terminated (SIGTERM)"), err[-1000:]
    assert not (out / "leaderboard.csv").exists() and not out.exists()
    assert os.listdir(tmp_path) == []
