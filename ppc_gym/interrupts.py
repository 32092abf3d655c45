"""Ctrl-C (SIGINT) and SIGTERM, recorded as well as raised.

`ppc-gym`'s main installs `handler` for both signals: it raises KeyboardInterrupt, as Python's own
SIGINT handler does, and records the signal first. A KeyboardInterrupt raised where a library swallows
it (a numba finalizer, a casadi callback, a log call) is then not lost: `check()` raises it again, and
the atomic writes (`ppc_gym.atomic`) call it before a file or folder takes its final name, so that an
interrupted command never leaves a result or a cache entry that reads as complete.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_received: list[int] = []
_active = [False]  # inside `installed()`: outside it (a library caller) nothing is recorded


def _name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def record(signum: int) -> None:
    """Note a signal that a handler other than `handler` holds back (it is raised later by `check`)."""
    if _active[0]:
        _received.append(int(signum))


def handler(signum, frame):
    """SIGINT and SIGTERM alike: recorded, then raised as KeyboardInterrupt('SIGINT' / 'SIGTERM')."""
    record(signum)
    raise KeyboardInterrupt(_name(signum))


def is_raising(current) -> bool:
    """Whether a signal's current handler raises KeyboardInterrupt (Python's SIGINT default or ours)."""
    return current is handler or current is signal.default_int_handler


def pending() -> int | None:
    """The first signal received since `installed()` began, or None."""
    return _received[0] if _received else None


def check() -> None:
    """Raise KeyboardInterrupt if a signal was received (whether or not its first raise was swallowed)."""
    if _received:
        raise KeyboardInterrupt(_name(_received[0]))


def exit_code(default: int = 130) -> int:
    """128 + the signal received (130 for SIGINT, 143 for SIGTERM); `default` when none was recorded."""
    return 128 + _received[0] if _received else default


def _unraisable(previous):
    def hook(unraisable):
        # a KeyboardInterrupt raised inside a finalizer is printed, then dropped: it is recorded, and
        # check() raises it again where it can unwind the command
        if isinstance(unraisable.exc_value, KeyboardInterrupt) or (
            unraisable.exc_type is not None and issubclass(unraisable.exc_type, KeyboardInterrupt)
        ):
            if not _received:
                record(signal.SIGINT)
            return
        previous(unraisable)

    return hook


@contextlib.contextmanager
def installed():
    """`handler` for SIGINT and SIGTERM (main thread only), a quiet record of KeyboardInterrupts raised in
    finalizers, and a fresh record; all restored on the way out."""
    _received.clear()
    if threading.current_thread() is not threading.main_thread():  # signals can only be set there
        yield
        return
    _active[0] = True
    previous = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _unraisable(previous_hook)
    try:
        yield
    finally:
        _active[0] = False
        sys.unraisablehook = previous_hook
        for sig, old in previous.items():
            signal.signal(sig, old)
        _received.clear()
