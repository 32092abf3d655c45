"""Many workers on one Optuna study on a real PostgreSQL server that these tests start themselves
(initdb + pg_ctl on a loopback port in a temporary folder): the budget over all workers, a SIGKILLed
worker, a resume after an interrupt in the paper's trial, and optuna-dashboard reading the study."""

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request

import optuna
import pytest

from ppc_gym.cli import main
from ppc_gym.tasks import load_task
from ppc_gym.tuning.local_postgres import free_port, missing_reason, throwaway_server
from ppc_gym.tuning.optuna_tuner import load_search_space, open_storage, open_study, trial_counts
from test_tuning import small_space  # tests/ is on the path, as for battery.py

WORKER = [sys.executable, "-m", "ppc_gym.cli", "tune-worker"]


@pytest.fixture(scope="module")
def postgres_url():
    reason = missing_reason()
    if reason:
        pytest.skip(reason)
    with throwaway_server() as url:
        yield url


def load(url, name):
    return optuna.load_study(study_name=name, storage=open_storage(url, None))


def finished(study):
    return [t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED")]


def param_sets(study):
    return [tuple(sorted(t.params.items())) for t in study.trials if t.params and t.state.name != "FAIL"]


def wait_for(condition, timeout_s=120.0, what="condition"):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        found = condition()
        if found:
            return found
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_two_workers_spend_exactly_the_budget_with_no_repeats(postgres_url, tmp_path, capsys):
    args = [
        "tune",
        "case1",
        "--space",
        str(small_space(tmp_path)),
        "--trials",
        "10",
        "--workers",
        "2",
        "--storage",
        postgres_url,
        "--study",
        "two_workers",
        "--heartbeat",
        "1",
        "--out",
        str(tmp_path / "t"),
    ]
    assert main(args) == 0
    study = load(postgres_url, "two_workers")
    assert len(finished(study)) == 10
    assert all(t.user_attrs.get("over_budget") for t in study.trials if t.state.name == "FAIL")
    assert {t.user_attrs["worker"] for t in finished(study)} == {"w0", "w1"}  # both worked
    assert len(set(param_sets(study))) == len(param_sets(study))
    assert sum(bool(t.user_attrs.get("paper")) for t in study.trials) == 1
    assert (tmp_path / "t" / "best_gains.yaml").exists() and (tmp_path / "t" / "evaluation" / "summary.csv").exists()
    assert "after" in capsys.readouterr().out


def test_sqlite_refuses_several_workers(tmp_path, capsys):
    assert main(["tune", "case1", "--trials", "2", "--workers", "2", "--out", str(tmp_path / "t")]) == 2
    assert "SQLite is single-process" in capsys.readouterr().err


def test_a_sigkilled_worker_loses_nothing_and_its_trial_is_retried(postgres_url, tmp_path):
    task, space = load_task("case1"), load_search_space(small_space(tmp_path, (0.0, 1.8)))
    study, _, _ = open_study(
        task, space, n_trials=12, storage=postgres_url, study_name="killed", worker="main", heartbeat_s=1
    )
    command = [*WORKER, "--storage", postgres_url, "--study", "killed", "--heartbeat", "1"]
    victim = subprocess.Popen([*command, "--worker-id", "victim"])
    survivor = subprocess.Popen(
        [*command, "--worker-id", "survivor", "--out", str(tmp_path / "s")], stdout=subprocess.DEVNULL
    )

    def victim_mid_trial():
        trials = study.get_trials(deepcopy=False)
        done = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED") and t.user_attrs.get("worker") == "victim"]
        running = [t for t in trials if t.state.name == "RUNNING" and t.user_attrs.get("worker") == "victim"]
        return (done, running[0].number) if done and running else None

    before, killed = wait_for(victim_mid_trial, what="the victim to finish a trial and start another")
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    assert survivor.wait(timeout=180) == 0
    study = load(postgres_url, "killed")
    after = {t.number: t for t in study.trials}
    assert all(after[t.number].state == t.state and after[t.number].value == t.value for t in before)
    assert after[killed].state.name == "FAIL"  # failed by the stale heartbeat, not left RUNNING
    retries = [t for t in study.trials if t.system_attrs.get("failed_trial") == killed]
    assert len(retries) == 1 and retries[0].state.name in ("COMPLETE", "PRUNED")
    assert retries[0].params == after[killed].params
    assert len(finished(study)) == 12 and "RUNNING" not in trial_counts(study)
    # the worker that finished the budget wrote the summary
    assert (tmp_path / "s" / "best_gains.yaml").exists() and (tmp_path / "s" / "evaluation" / "summary.csv").exists()


def test_sqlite_resume_after_a_sigkill_fails_and_retries_the_killed_trial(tmp_path):
    out = tmp_path / "t"
    args = [
        "tune",
        "case1",
        "--space",
        str(small_space(tmp_path, (0.0, 1.8))),
        "--trials",
        "4",
        "--heartbeat",
        "1",
        "--out",
        str(out),
    ]
    first = subprocess.Popen([sys.executable, "-m", "ppc_gym.cli", *args], stderr=subprocess.DEVNULL)
    url = f"sqlite:///{out / 'optuna.db'}"

    def second_trial_running():
        try:
            trials = optuna.load_study(study_name="case1_space", storage=open_storage(url, None)).trials
        except Exception:  # the file, its tables or the study may not exist yet
            return None
        done = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED")]
        running = [t.number for t in trials if t.state.name == "RUNNING" and "worker" in t.user_attrs]
        return (done, running[0]) if done and running else None

    before, killed = wait_for(second_trial_running, what="a finished trial and a running one")
    first.kill()
    first.wait()
    assert main(args) == 0
    study = load(url, "case1_space")
    after = {t.number: t for t in study.trials}
    assert all(after[t.number].value == t.value for t in before)
    assert after[killed].state.name == "FAIL"
    assert [
        t.state.name in ("COMPLETE", "PRUNED") for t in study.trials if t.system_attrs.get("failed_trial") == killed
    ] == [True]
    assert len(finished(study)) == 4


def test_resume_after_an_interrupt_in_the_papers_trial_on_postgres(postgres_url, tmp_path, capsys):
    args = [
        "tune",
        "case1",
        "--space",
        str(small_space(tmp_path, (0.0, 1.8))),
        "--trials",
        "3",
        "--storage",
        postgres_url,
        "--study",
        "interrupted",
        "--heartbeat",
        "1",
        "--out",
        str(tmp_path / "t"),
    ]
    first = subprocess.Popen([sys.executable, "-m", "ppc_gym.cli", *args], stderr=subprocess.DEVNULL)
    storage = open_storage(postgres_url, None)

    def paper_running():
        try:
            study = optuna.load_study(study_name="interrupted", storage=storage)
        except KeyError:
            return False
        return any(t.user_attrs.get("paper") and t.state.name == "RUNNING" for t in study.get_trials(deepcopy=False))

    wait_for(paper_running, what="the paper's trial to run")
    first.send_signal(signal.SIGINT)
    assert first.wait(timeout=60) == 130
    assert main(args) == 0
    study = load(postgres_url, "interrupted")
    paper = [t for t in study.trials if t.user_attrs.get("paper")]
    assert [t.state.name for t in paper] == ["FAIL", "COMPLETE"]
    assert len(finished(study)) == 3
    assert f"paper's gains: {paper[1].value:.4f}" in capsys.readouterr().out
    assert (tmp_path / "t" / "evaluation" / "summary.csv").exists()


def test_optuna_dashboard_reads_the_study_over_http(postgres_url, tmp_path):
    pytest.importorskip("optuna_dashboard", reason="optuna-dashboard is in the `postgres` extra")
    assert (
        main(
            [
                "tune",
                "case1",
                "--space",
                str(small_space(tmp_path)),
                "--trials",
                "3",
                "--storage",
                postgres_url,
                "--study",
                "watched",
                "--heartbeat",
                "1",
                "--out",
                str(tmp_path / "t"),
            ]
        )
        == 0
    )
    port = free_port()
    url = postgres_url.replace("postgresql://", "postgresql+psycopg://")  # the dashboard's SQLAlchemy URL
    dashboard = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from optuna_dashboard._cli import main; main()",
            url,
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:

        def studies():
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=5) as reply:
                    return json.load(reply)["study_summaries"]
            except OSError:
                return None

        listed = {s["study_name"]: s for s in wait_for(studies, timeout_s=60, what="the dashboard")}
        with urllib.request.urlopen(
            f"http://127.0.0.1:{port}/api/studies/{listed['watched']['study_id']}", timeout=10
        ) as reply:
            detail = json.load(reply)
        study = load(postgres_url, "watched")
        assert len(detail["trials"]) == len(study.trials)
        assert sorted(t["number"] for t in detail["trials"] if t["state"] == "Complete") == sorted(
            t.number for t in study.trials if t.state.name == "COMPLETE"
        )
    finally:
        dashboard.terminate()
        dashboard.wait(timeout=30)


def test_tune_worker_refuses_sqlite_and_names_a_missing_study(postgres_url, tmp_path, capsys):
    assert main(["tune-worker", "--storage", f"sqlite:///{tmp_path / 'x.db'}", "--study", "s"]) == 2
    assert "SQLite is single-process" in capsys.readouterr().err
    assert main(["tune-worker", "--storage", postgres_url, "--study", "no_such_study"]) == 2
    assert "no_such_study" in capsys.readouterr().err


def test_ctrl_c_on_tune_reaches_its_workers(postgres_url, tmp_path):
    args = [
        "tune",
        "case1",
        "--space",
        str(small_space(tmp_path, (0.0, 1.8))),
        "--trials",
        "400",
        "--workers",
        "2",
        "--storage",
        postgres_url,
        "--study",
        "ctrl_c",
        "--heartbeat",
        "1",
        "--out",
        str(tmp_path / "t"),
    ]
    parent = subprocess.Popen([sys.executable, "-m", "ppc_gym.cli", *args], stderr=subprocess.DEVNULL)
    storage = open_storage(postgres_url, None)

    def workers_running():
        try:
            trials = optuna.load_study(study_name="ctrl_c", storage=storage).get_trials(deepcopy=False)
        except KeyError:
            return False
        finished_by = {t.user_attrs.get("worker") for t in trials if t.state.name in ("COMPLETE", "PRUNED")}
        return finished_by >= {"w0", "w1"} and any(t.state.name == "RUNNING" for t in trials)

    wait_for(workers_running, what="both workers to have run a trial")
    parent.send_signal(signal.SIGINT)
    assert parent.wait(timeout=90) == 130
    study = load(postgres_url, "ctrl_c")
    assert "RUNNING" not in trial_counts(study)  # the workers were interrupted too: their trials ended FAIL
    assert len(finished(study)) < 400


def _open_fresh(url, barrier, queue):
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    barrier.wait(timeout=60)
    try:
        study = optuna.create_study(study_name="s", storage=open_storage(url), load_if_exists=True)
        queue.put(("ok", study.study_name))
    except Exception as exc:  # reported, not lost in the child
        queue.put(("failed", f"{type(exc).__name__}: {exc}"))


def test_many_processes_opening_one_fresh_postgres_database_at_once_all_succeed(postgres_url):
    """Two `tune` on one new database failed 2 of 3 times (duplicate key value violates unique constraint
    "pg_type_typname_nsp_index"): the schema's creation is retried a few times with a short backoff."""
    import multiprocessing

    import psycopg

    with psycopg.connect(postgres_url, autocommit=True) as conn:
        conn.execute("CREATE DATABASE fresh_at_once")
    url = postgres_url.rsplit("/", 1)[0] + "/fresh_at_once"
    ctx, n = multiprocessing.get_context("spawn"), 4
    barrier, queue = ctx.Barrier(n), ctx.Queue()
    workers = [ctx.Process(target=_open_fresh, args=(url, barrier, queue)) for _ in range(n)]
    for w in workers:
        w.start()
    results = [queue.get(timeout=180) for _ in workers]
    for w in workers:
        w.join(timeout=60)
    assert results == [("ok", "s")] * n, results


def test_tune_survives_a_database_restart(postgres_url, tmp_path):
    """A PostgreSQL restart during `tune` ended it with rc 1 and tracebacks: connections are checked before
    use (pool_pre_ping) and the trial loop retries a lost connection; the study's budget is then spent."""
    from ppc_gym.tuning.local_postgres import restart

    args = ["tune", "case1", "--space", str(small_space(tmp_path)), "--trials", "4", "--storage", postgres_url]
    args += ["--study", "restarted", "--heartbeat", "1", "--out", str(tmp_path / "t")]
    proc = subprocess.Popen([sys.executable, "-m", "ppc_gym.cli", *args], stderr=subprocess.PIPE)
    storage = open_storage(postgres_url, None)

    def first_finished():
        try:
            study = optuna.load_study(study_name="restarted", storage=storage)
        except KeyError:
            return False
        return len(finished(study)) >= 1

    wait_for(first_finished, what="the first trial")
    restart(postgres_url, down_s=1.0)
    err = proc.communicate(timeout=300)[1].decode()
    assert proc.returncode == 0, err[-3000:]
    assert len(finished(load(postgres_url, "restarted"))) == 4
    assert (tmp_path / "t" / "best_gains.yaml").exists()
