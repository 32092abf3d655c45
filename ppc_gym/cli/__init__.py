"""`ppc-gym`: run, compare and sweep controllers on the tasks of envs/."""

# The commands are thin: each module of this package parses its flags and prints, over library functions
# (ppc_gym.runs, oracle, tuning.optuna_tuner / tune_study, tuning.rl, comparison). Here: the parser that
# gathers them, and `main` (exit codes, Ctrl-C and SIGTERM).

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading

import yaml

from ppc_gym import interrupts, progress
from ppc_gym._version import __version__
from ppc_gym.atomic import check_writable
from ppc_gym.cli import oracle, rl, runs, tune, tuners
from ppc_gym.cli.args import _Parser
from ppc_gym.cli.output import check_out_file, compare_table, holds_results, output_dir, table
from ppc_gym.cli.oracle import cmd_oracle
from ppc_gym.cli.rl import cmd_train_rl
from ppc_gym.cli.runs import cmd_compare, cmd_run, cmd_sweep
from ppc_gym.cli.tune import cmd_tune, cmd_tune_worker
from ppc_gym.cli.tuners import cmd_compare_tuners
from ppc_gym.planning.planner import PlanningError
from ppc_gym.results import outcome
from ppc_gym.runs import compare, run_one

__all__ = [  # what `from ppc_gym.cli import ...` gave before the commands had modules of their own
    "build_parser",
    "check_out_file",
    "cmd_compare",
    "cmd_compare_tuners",
    "cmd_oracle",
    "cmd_run",
    "cmd_sweep",
    "cmd_train_rl",
    "cmd_tune",
    "cmd_tune_worker",
    "compare",
    "compare_table",
    "holds_results",
    "main",
    "outcome",
    "output_dir",
    "run_one",
    "table",
]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="ppc-gym", description=__doc__)
    parser.add_argument("--version", action="version", version=f"ppc-gym {__version__}")
    parser.add_argument(
        "-q", "--quiet", action="store_true", help="no progress bars (shown only where stderr is a terminal anyway)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for command in (runs, oracle, tune, rl, tuners):  # in the order of --help
        command.add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The CLI: 0 done, 1 a result that failed its own check, 2 a clear error (one line), 130 / 143
    stopped by Ctrl-C / SIGTERM (one line, no traceback; folders being written are removed). SIGTERM
    raises as Ctrl-C does, and both are recorded (`ppc_gym.interrupts`), so that one a library swallowed
    still stops the command before it writes anything that reads as complete. Until the command starts
    (importing, parsing the flags), the CLI's process has the handlers of `ppc_gym._startup`."""
    code = None
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # --help (0) or a usage error (2, its one line already printed)
            code = exc.code
            return code
        progress.QUIET[0] = args.quiet
        with interrupts.installed():
            try:
                code = _run_command(args)
            except KeyboardInterrupt:
                code = interrupts.exit_code()
                print(f"ppc-gym: {_how(code)}; folders being written were removed, complete ones kept", file=sys.stderr)
    finally:
        if argv is None:  # the program itself (not a caller in Python): its exit, too, stops at a signal
            _late_signals_end_at_once(code)
    return code


def _how(code: int) -> str:
    return {130: "interrupted", 143: "terminated (SIGTERM)"}.get(code, "interrupted")


def _late_signals_end_at_once(code: int | None) -> None:
    """A Ctrl-C or SIGTERM after the command, while the interpreter exits (atexit handlers, library
    finalizers: up to a second), would end the process by Python's defaults: killed by the signal,
    with no line, or a KeyboardInterrupt traceback. It ends it at once instead, with the status and one
    line that a signal during the command gives (or silently, with the status, after an interrupted
    command); what the command wrote is whole already."""
    if threading.current_thread() is not threading.main_thread():
        return

    def late(signum, frame):
        status = 128 + signum
        if code not in (130, 143):
            print(f"ppc-gym: {_how(status)} as it exited; the command had finished", file=sys.stderr)
        with contextlib.suppress(Exception):
            sys.stdout.flush()
            sys.stderr.flush()
        os._exit(code if code in (130, 143) else status)

    for sig in interrupts.SIGNALS:
        signal.signal(sig, late)


def _run_command(args) -> int:
    try:
        if getattr(args, "out", None):  # before any simulation: a run must be able to keep its results
            check_out_file(args.out) if getattr(args, "out_is_file", False) else check_writable(args.out)
        code = args.func(args)
        interrupts.check()  # a signal that a library swallowed on the way: not a success
        return code
    # ImportError: an extra not installed (rl, oracle, postgres); its message says which
    except (ValueError, FileNotFoundError, KeyError, PlanningError, yaml.YAMLError, ImportError) as exc:
        print(f"ppc-gym: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # permissions, a full disk: name the file
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ppc-gym: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
