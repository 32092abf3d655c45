"""Ctrl-C or SIGTERM while `ppc-gym` is still starting: one line and 130 / 143, not a traceback (issue 27).

`ppc_gym.cli.main` installs its handlers (`ppc_gym.interrupts`) only once `ppc_gym.cli` is imported,
0.6-0.9 s after the command starts. Until then Python's defaults held: SIGINT raised KeyboardInterrupt
inside whichever import was running (a traceback), SIGTERM killed the process with no line. Nothing has
been written so early, so the handlers here leave at once (os._exit) after one line on fd 2. `main`
replaces them with its own as it starts the command; until then (parsing the flags) they stay.

`ppc_gym/__init__.py` imports this module first, and importing it is what installs the handlers, but only
when this process is the CLI: the console script (`ppc-gym`) or `python -m ppc_gym.cli`. A library import
(a script, a notebook, pytest, a multiprocessing child of the CLI) keeps its signal handlers untouched,
and so does a handler set on purpose (SIG_IGN in a background job), and a thread other than the main one.
"""

import os
import sys

try:  # the C module: `signal` would first import enum (8 ms, while a signal would still get the default)
    import _signal as signal
except ImportError:  # not CPython
    import signal

SCRIPTS = ("ppc-gym", "ppc-gym.exe", "ppc-gym-script.py", "ppc-gym-script.pyw")  # as pip writes them
MODULES = ("ppc_gym.cli", "ppc_gym.cli.__main__")
LINES = {
    signal.SIGINT: b"ppc-gym: interrupted while starting; nothing was written\n",
    signal.SIGTERM: b"ppc-gym: terminated (SIGTERM) while starting; nothing was written\n",
}


def is_cli(argv: list[str], orig_argv: list[str]) -> bool:
    """Whether the interpreter was started as the `ppc-gym` command, from sys.argv and sys.orig_argv
    (what the interpreter was given) as they are while `ppc_gym` is first imported."""
    if not argv or len(orig_argv) <= len(argv):
        return False
    given = orig_argv[len(orig_argv) - len(argv) :]  # the script (or -m's module) and its arguments
    if given[1:] != argv[1:]:  # sys.argv replaced: a multiprocessing spawn child holds its parent's
        return False
    if argv[0] == "-m":  # `python -m MODULE` while runpy imports MODULE's packages ("-m M" or "-mM")
        return given[0].removeprefix("-m") in MODULES
    return given[0] == argv[0] and os.path.basename(argv[0]) in SCRIPTS


def _leave(signum, frame):
    try:
        os.write(2, LINES[signum])
    except OSError:  # stderr closed: the status still tells
        pass
    os._exit(128 + signum)


def _install() -> None:
    if not is_cli(sys.argv, getattr(sys, "orig_argv", [])):
        return
    for sig in LINES:
        if signal.getsignal(sig) not in (signal.default_int_handler, signal.SIG_DFL):
            continue  # ignored (a background job's SIGINT) or set by whoever embeds Python: left alone
        try:
            signal.signal(sig, _leave)
        except ValueError:  # not the main thread: signals can only be set there
            return


_install()
