"""The env worker processes of RL training (stable-baselines3's SubprocVecEnv, forked by multiprocessing's
forkserver), around commands that may train: they ignore Ctrl-C, and an interrupted command ends them
before the folder they write into is removed."""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.forkserver
import os
import signal
import threading
import time
from pathlib import Path


@contextlib.contextmanager
def env_workers():
    """Around work that may train RL in env workers: the workers ignore Ctrl-C, and an interrupted work
    ends them before the enclosing atomic_dir removes its folder (a live worker still writes its monitor
    file there)."""
    ignore_ctrl_c()
    try:
        yield
    except BaseException:
        end_env_workers()
        raise


def ignore_ctrl_c() -> None:
    """Ctrl-C reaches every process of the terminal's group: stable-baselines3's env workers, forked by
    multiprocessing's forkserver, would each print a KeyboardInterrupt traceback. A forkserver started with
    SIGINT ignored forks workers that ignore it too (Python keeps an inherited SIG_IGN); this process still
    gets Ctrl-C and unwinds, and the workers end when their pipes close. (A Ctrl-C in the few milliseconds
    the forkserver takes to start is lost; tuning/rl/envs.py's make_vec_env also makes each worker ignore SIGINT
    once it builds its env, and train() closes them on the way out.)"""
    if threading.current_thread() is not threading.main_thread():
        return  # signals can only be set from the main thread
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        multiprocessing.forkserver.ensure_running()
    except ChildProcessError:
        pass  # a forkserver this process did not start (inherited over a fork): its workers ignore Ctrl-C themselves
    finally:
        signal.signal(signal.SIGINT, previous)


def end_env_workers(wait_s: float = 10.0) -> None:
    """End the env workers an interrupted training left (they ignore Ctrl-C, see above): the processes this
    one started and, where /proc lists processes, any child of the forkserver whose start Ctrl-C cut short
    (no process object knows it, and it would still write its monitor file into the folder being removed)."""
    workers = multiprocessing.active_children()
    for worker in workers:
        worker.terminate()
    for worker in workers:
        worker.join(wait_s)
    server = getattr(multiprocessing.forkserver._forkserver, "_forkserver_pid", None)
    strays = _live_children(server) if server else []
    for pid in strays:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGTERM)
    deadline = time.monotonic() + wait_s
    while strays and time.monotonic() < deadline:
        time.sleep(0.02)
        strays = [pid for pid in strays if pid in _live_children(server)]


def _live_children(parent: int) -> list[int]:
    """Pids of `parent`'s children that have not ended (zombies count as ended), from /proc; [] without it."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError, IndexError, ValueError):
            state, ppid = stat.read_text().rsplit(")", 1)[1].split()[:2]
            if int(ppid) == parent and state != "Z":
                found.append(int(stat.parent.name))
    return found
