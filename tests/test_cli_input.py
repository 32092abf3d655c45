"""`ppc-gym` as a user mistypes it: every odd flag value is refused before any work, in one line that names
the flag, what it accepts and what was given (exit 2); Ctrl-C exits 130 without a traceback."""

import copy
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ppc_gym import cli
from ppc_gym.cli import build_parser, main


def _parses(argv) -> bool:
    try:
        build_parser().parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2
        return False
    return True


@pytest.mark.parametrize("flag", ["--seed", "--q-noise", "--dq-noise", "--out"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "0", "0.5", "1.5", "abc", "", " "])
def test_tune_takes_the_common_flags_with_the_same_checks_as_run(flag, value, capsys):
    """`tune` gets --seed, --out and the plant flags from _add_common_flags: one declaration, one parser."""
    assert _parses(["tune", "case1", flag, value]) == _parses(["run", "case1", flag, value]), (flag, value)
    capsys.readouterr()


def test_tune_has_no_overwrite_flag_it_would_ignore(capsys):
    """A study in --out is resumed, never replaced: `tune` does not offer --overwrite."""
    assert not _parses(["tune", "case1", "--overwrite"])
    assert "--overwrite" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["train-rl"], ["compare-tuners", "case1"]])
@pytest.mark.parametrize("value", ["-1", "1.5", "", "nan", "a", "0,-2", "1,1"])
def test_bad_seeds_are_a_usage_error_naming_the_flag_the_rule_and_the_value(tmp_path, capsys, command, value):
    with pytest.raises(SystemExit) as exc:  # at parse time: nothing is loaded, trained or tuned
        build_parser().parse_args(command + ["--seeds", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "argument --seeds" in err and "distinct whole numbers >= 0" in err and repr(value) in err, err
    assert main(command + ["--seeds", value, "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


def test_good_seeds_parse_to_whole_numbers():
    assert build_parser().parse_args(["train-rl", "--seeds", "0, 2,7"]).seeds == [0, 2, 7]
    assert build_parser().parse_args(["compare-tuners", "case1", "--seeds", "3"]).seeds == [3]


def test_compare_tuners_leaves_its_arguments_as_parsed(tmp_path, monkeypatch, capsys):
    """The command computes its tuner list in locals: the namespace it was given is not written to."""
    import ppc_gym.comparison as comparison

    seen = {}

    def fake_compare_tuners(settings, out, make_figures=True):
        seen["settings"] = settings
        return {}

    monkeypatch.setattr(comparison, "compare_tuners", fake_compare_tuners)
    monkeypatch.setattr(comparison, "markdown", lambda board, settings: "table")
    monkeypatch.setattr(comparison, "aims", lambda board, variants: "aims")
    args = build_parser().parse_args(
        ["compare-tuners", "case2", "--tune-variant", "ideal", "--out", str(tmp_path / "t")]
    )
    before = copy.deepcopy(vars(args))
    assert cli.cmd_compare_tuners(args) == 0
    assert vars(args) == before
    # no policy is shipped for case2 tuned on the ideal plant: the default tuners leave rl out, and say so
    assert "rl" not in seen["settings"].tuners and "paper" in seen["settings"].tuners
    assert "leave 'rl' out" in capsys.readouterr().err


def test_sweep_leaves_its_arguments_as_parsed(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake_compare(task, controllers, payloads, out, seed=0, options=None):
        seen["payloads"] = payloads
        return []

    monkeypatch.setattr(cli.runs, "compare", fake_compare)  # the command's module (ppc_gym/cli/runs.py)
    monkeypatch.setattr(cli.runs, "compare_table", lambda rows: "")
    args = build_parser().parse_args(["sweep", "case1", "--points", "3", "--out", str(tmp_path / "s")])
    before = copy.deepcopy(vars(args))
    assert cli.cmd_sweep(args) == 0
    assert vars(args) == before  # --max stays unset; the task's 2.2 kg is a local
    assert seen["payloads"] == [0.0, 1.1, 2.2] and all(type(p) is float for p in seen["payloads"])


def test_oracle_out_is_a_file_that_may_already_exist_but_not_a_folder(tmp_path, monkeypatch, capsys):
    import ppc_gym.oracle as oracle

    monkeypatch.setattr(oracle, "physical_limits", lambda *a, **k: [])
    old = tmp_path / "limits.json"
    old.write_text("[]")
    assert main(["oracle", "case1", "--out", str(old)]) == 0  # rewritten, like any output file
    assert main(["oracle", "case1", "--out", str(tmp_path / "new" / "limits.json")]) == 0
    capsys.readouterr()

    def must_not_run(*a, **k):
        raise AssertionError("the oracle ran although its --out cannot be written")

    monkeypatch.setattr(oracle, "physical_limits", must_not_run)
    assert main(["oracle", "case1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "--out" in err and str(tmp_path) in err and "folder" in err and len(err.splitlines()) == 1


# (argv, what the one-line error must hold): the flag (or argument) and the value given
ODD_INPUT = [
    (["run", "case1", "--payload", "nan"], ["--payload", "nan"]),
    (["run", "case1", "--payload", "-1"], ["--payload", "-1"]),
    (["run", "case1", "--payload", "9"], ["--payload", "9"]),
    (["run", "case1", "--q-noise", "-1"], ["--q-noise", "-1"]),
    (["run", "case1", "--dq-noise", "inf"], ["--dq-noise", "inf"]),
    (["run", "case1", "--seed", "1.5"], ["--seed", "1.5"]),
    (["run", "case1", "--controller", ""], ["--controller", "''"]),
    (["run", "case1", "--gains", ""], ["--gains", "''"]),
    (["run", ""], ["task", "''"]),
    (["compare", "case1", "--payload", "0,-1"], ["--payload", "-1"]),
    (["compare", "case1", "--controllers", ","], ["--controllers", "','"]),
    (["sweep", "case1", "--points", "1"], ["--points", ">= 2", "'1'"]),
    (["sweep", "case1", "--min", "-1"], ["--min", "-1"]),
    (["sweep", "case1", "--max", "5"], ["--max", "5"]),
    (["sweep", "case1", "--min", "2", "--max", "1"], ["--min", "--max", "2", "1"]),
    (["oracle", "case1", "--t-u", "nan"], ["--t-u", "nan"]),
    (["oracle", "case1", "--t-u", "-1"], ["--t-u", ">= 0", "'-1'"]),
    (["oracle", "case1", "--t-u", "0.3", "--t-end", "0.1"], ["--t-end", "--t-u", "0.3", "0.1"]),
    (["oracle", "case1", "--payload", "9"], ["--payload", "9"]),
    (["oracle", "case1", "--random-starts", "-1"], ["--random-starts", ">= 0", "'-1'"]),
    (["compare", "case1", "--payload", "0,0"], ["--payload", "distinct", "'0,0'"]),
    (["compare", "case1", "--controllers", "ppc,ppc"], ["--controllers", "distinct", "'ppc,ppc'"]),
    (["compare-tuners", "case1", "--tuners", "paper,paper"], ["--tuners", "distinct", "'paper,paper'"]),
    (["tune", "case1", "--trials", "0"], ["--trials", ">= 1", "'0'"]),
    (["tune", "case1", "--workers", "-2"], ["--workers", "'-2'"]),
    (["tune", "case1", "--budget-sim-s", "inf"], ["--budget-sim-s", "> 0", "'inf'"]),
    (["tune", "case1", "--heartbeat", "0"], ["--heartbeat", "'0'"]),
    (["tune", "case1", "--q-noise", "nan"], ["--q-noise", "'nan'"]),
    (["tune", "case1", "--space", ""], ["--space", "''"]),
    (["tune-worker", "--storage", "journal:/nonexistent/j.log", "--study", "s"], ["--storage", "journal:"]),
    (["tune-worker", "--storage", "journal:j.log", "--study", ""], ["--study", "''"]),
    (["train-rl", "--timesteps", "0"], ["--timesteps", "'0'"]),
    (["train-rl", "--wall-budget", "nan"], ["--wall-budget", "'nan'"]),
    (["train-rl", "--sim-budget", "-1"], ["--sim-budget", "'-1'"]),
    (["train-rl", "--config", ""], ["--config", "''"]),
    (["compare-tuners", "case1", "--budget", "-1"], ["--budget", "'-1'"]),
    (["compare-tuners", "case1", "--jobs", "0"], ["--jobs", "'0'"]),
    (["compare-tuners", "case1", "--held-out", "-1"], ["--held-out", "-1"]),
    (["compare-tuners", "case1", "--held-out", "0,2"], ["--held-out", "--train-payloads", "[0.0]"]),
    (["compare-tuners", "case1", "--train-payloads", "3"], ["--train-payloads", "3"]),
    (
        ["compare-tuners", "case1", "--variants", "ideal,wet"],
        ["--variants", "ideal,delay,delay2,noise,heavy-links", "wet"],
    ),
    (["compare-tuners", "case1", "--tune-variant", "wet"], ["--tune-variant", "wet"]),
]


@pytest.mark.parametrize("argv, names", ODD_INPUT, ids=[" ".join(a) for a, _ in ODD_INPUT])
def test_odd_input_gets_one_line_naming_the_flag_and_the_value_and_no_folder(tmp_path, capsys, argv, names):
    out = tmp_path / "out"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error:" in err and "Traceback" not in err, err
    assert all(name in err for name in names), (names, err)
    assert not out.exists()


@pytest.mark.parametrize("command", [["run", "case1"], ["compare", "case1"], ["tune", "case1"], ["train-rl"]])
def test_an_out_that_cannot_hold_results_is_refused_before_any_work(tmp_path, capsys, command):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for out, said in ((blocker, "existing file"), (blocker / "below", "is a file"), ("", "''")):
        assert main(command + ["--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert "--out" in err and said in err and len(err.splitlines()) == 1, err


def test_a_study_storage_that_cannot_be_used_is_one_line_naming_it(tmp_path, capsys):
    """A folder, a file that is no database or journal: refused while parsing; a server that is not there,
    a broken default optuna.db: refused when opened, in one line (SQLAlchemy's errors span several)."""
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    for storage in (f"journal:{tmp_path}", f"sqlite:///{tmp_path}", f"sqlite:///{text}", f"journal:{text}"):
        for command in (["tune", "case1", "--trials", "1"], ["tune-worker", "--study", "s"]):
            assert main(command + ["--storage", storage]) == 2
            err = capsys.readouterr().err.strip()
            assert "argument --storage" in err and repr(storage) in err and len(err.splitlines()) == 1, err
    out = tmp_path / "tune"
    out.mkdir()
    (out / "optuna.db").write_bytes(b"SQLite format 3\x00" + b"\xff" * 200)  # torn
    for argv in (
        ["tune", "case1", "--trials", "1", "--out", str(out)],
        ["tune", "case1", "--trials", "1", "--storage", "postgresql://nobody@127.0.0.1:1/db"],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "--storage" in err and "cannot be used" in err and len(err.splitlines()) == 1, err
        assert "Traceback" not in err


def test_version_is_printed(capsys):
    from ppc_gym import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"ppc-gym {__version__}"


def test_help_of_every_command_exits_0(capsys):
    commands = build_parser()._subparsers._group_actions[0].choices
    assert set(commands) >= {"run", "compare", "sweep", "oracle", "tune", "tune-worker", "train-rl", "compare-tuners"}
    for name in commands:
        assert main([name, "--help"]) == 0
        assert f"usage: ppc-gym {name}" in capsys.readouterr().out


def _interrupt_once_started(argv, started: str, out) -> tuple[int, str]:
    """Start `ppc-gym argv`, press Ctrl-C once its stderr shows `started`; (exit code, stderr)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "ppc_gym.cli", *argv, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={
            **os.environ,
            "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
            "PPC_GYM_PROGRESS": "1",
        },  # bars in the pipe
    )
    seen = b""
    deadline = time.monotonic() + 120
    while started.encode() not in seen and proc.poll() is None and time.monotonic() < deadline:
        seen += os.read(proc.stderr.fileno(), 4096)
    assert proc.poll() is None, f"ended before {started!r} was seen: {seen.decode()[-500:]}"
    proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=120)[1]
    return proc.returncode, (seen + rest).decode()


def test_ctrl_c_during_tune_exits_130_with_one_line_and_no_traceback(tmp_path):
    """Optuna logs the trial Ctrl-C ended with the KeyboardInterrupt's traceback; the CLI drops the traceback."""
    code, err = _interrupt_once_started(["tune", "case1", "--trials", "10000"], "Trial 2 ", tmp_path / "tune")
    assert code == 130 and "Traceback" not in err, err[-2000:]
    assert err.strip().splitlines()[-1].startswith("ppc-gym: interrupted")


def test_ctrl_c_during_a_run_exits_130_and_leaves_no_folder(tmp_path):
    code, err = _interrupt_once_started(["run", "case1"], "step/s", tmp_path / "run")
    assert code == 130 and "Traceback" not in err, err[-2000:]
    assert not (tmp_path / "run").exists() and os.listdir(tmp_path) == []


def test_main_returns_the_usage_error_code_instead_of_exiting():
    assert main(["run", "case1", "--seed", "-1"]) == 2
    assert main(["run", "--help"]) == 0


def test_an_interrupted_training_leaves_no_output_folder(tmp_path, monkeypatch, capsys):
    """train-rl trains every seed into a temporary sibling: Ctrl-C mid-training leaves no half-written --out."""
    import ppc_gym.tuning.rl as rl

    def interrupted(config, out, progress=True):
        (out / "seed0" / "checkpoints").mkdir(parents=True)
        (out / "seed0" / "monitor.csv").write_text("r,l,t\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(rl, "train_seeds", interrupted)
    out = tmp_path / "rl"
    assert main(["train-rl", "--timesteps", "10", "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_a_folder_no_command_wrote_is_never_replaced(tmp_path, capsys, overwrite):
    """--overwrite replaces a run folder whole: on a folder of someone's own files it would delete them."""
    mine = tmp_path / "thesis"
    (mine / ".git").mkdir(parents=True)
    (mine / "thesis.tex").write_text("years of work")
    assert main(["run", "case1", "--controller", "pid", "--out", str(mine), *overwrite]) == 2
    err = capsys.readouterr().err.strip()
    assert "--out" in err and str(mine) in err and "no ppc-gym command wrote" in err and len(err.splitlines()) == 1
    assert (mine / "thesis.tex").read_text() == "years of work" and (mine / ".git").is_dir()


def test_an_interrupted_comparison_may_be_overwritten(tmp_path, capsys):
    """Complete run folders without summary.csv (a compare stopped part way) are ppc-gym's: --overwrite works."""
    out = tmp_path / "cmp"
    assert main(["run", "case1", "--controller", "pid", "--out", str(out / "pid_0kg")]) == 0
    assert main(["compare", "case1", "--controllers", "pid", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["compare", "case1", "--controllers", "pid", "--out", str(out), "--overwrite"]) == 0
    assert (out / "summary.csv").is_file()


def _processes_in_session(sid: int) -> int:
    count = 0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # ended meanwhile
        count += int(fields[3]) == sid  # the session id, after state, ppid, pgrp
    return count


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="counts a session's processes in /proc")
def test_ctrl_c_during_training_exits_130_without_the_env_workers_tracebacks(tmp_path):
    """Ctrl-C goes to the whole process group: env workers still starting up (importing, building their env)
    printed a KeyboardInterrupt traceback each; now they ignore it, and the CLI ends them and its folder."""
    out = tmp_path / "rl"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ppc_gym.cli", "train-rl", "--timesteps", "100000", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own group, as a terminal's foreground job: killpg reaches all of it
    )
    deadline = time.monotonic() + 180
    # the CLI, multiprocessing's resource tracker and forkserver, and a worker
    while _processes_in_session(proc.pid) < 4 and time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    err = proc.communicate(timeout=120)[1].decode()
    assert proc.returncode == 130 and "Traceback" not in err, err[-3000:]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "argv, module",
    [(["train-rl"], "ppc_gym.tuning.rl"), (["oracle", "case1"], "ppc_gym.oracle"), (["tune", "case1"], "optuna")],
)
def test_a_missing_extra_is_one_line_not_a_traceback(tmp_path, monkeypatch, capsys, argv, module):
    """ppc_gym.tuning.rl and ppc_gym.oracle raise ImportError naming the extra to install: the CLI says it
    in one line (here the module is made unimportable, as an install without the extra would have it)."""
    monkeypatch.setitem(sys.modules, module, None)
    assert main(argv + ["--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ppc-gym: error:") and module in err and len(err.splitlines()) == 1, err


def test_a_full_disk_is_one_line_naming_the_file(tmp_path, monkeypatch, capsys):
    """A write that fails (ENOSPC at write or fsync) names the file: the OSError carries its path,
    and main prints it (it printed `ppc-gym: error: : No space left on device` before)."""
    import errno

    from ppc_gym import atomic

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def fake_run(args):
        atomic.write_text(Path(args.out) / "results.json", "{}")
        return 0

    monkeypatch.setattr(cli.runs, "cmd_run", fake_run)
    monkeypatch.setattr(atomic.os, "fsync", full)
    out = tmp_path / "out"
    assert main(["run", "case1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"ppc-gym: error: {out / 'results.json'}: No space left on device", err
    assert not list(out.glob(".results.json*"))  # no temporary sibling left behind
