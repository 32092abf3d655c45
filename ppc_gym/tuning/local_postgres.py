"""A throwaway PostgreSQL server on a loopback port in a temporary folder, for the distributed-tuning
tests and benchmark (`with throwaway_server() as url: ...`). Real studies use a real server; this one
only needs the server binaries (`initdb`, `pg_ctl`; Debian's package `postgresql`)."""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

# A throwaway server need not survive a crash: no waiting for the disk at each commit (every
# suggested parameter and user attribute of a trial is a commit of its own in Optuna's RDB storage).
NO_FLUSH = "-c fsync=off -c synchronous_commit=off -c full_page_writes=off"


def server_bin() -> Path | None:
    """The folder holding initdb and pg_ctl: on PATH, or Debian's /usr/lib/postgresql/VERSION/bin."""
    found = shutil.which("initdb")
    if found and shutil.which("pg_ctl"):
        return Path(found).resolve().parent
    for folder in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if (Path(folder) / "initdb").exists() and (Path(folder) / "pg_ctl").exists():
            return Path(folder)
    return None


def missing_reason() -> str | None:
    """Why no throwaway server can start here (None: it can)."""
    if server_bin() is None:
        return "PostgreSQL server binaries (initdb, pg_ctl) not found; install Debian's package postgresql"
    if os.geteuid() == 0 and shutil.which("runuser") is None:
        return "running as root: the server refuses root and runuser is missing to start it as 'postgres'"
    if os.geteuid() == 0:
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root and no 'postgres' user to run the server as"
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(command: list[str], log: Path) -> None:
    done = subprocess.run(command, capture_output=True, text=True, cwd="/")  # cwd: one user postgres may enter
    if done.returncode:
        server_log = log.read_text()[-2000:] if log.exists() else ""
        raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}): {done.stderr.strip()} {server_log}")


_SERVERS: dict[str, list[str]] = {}  # URL of a running throwaway server: its pg_ctl command, less the action


def restart(url: str, down_s: float = 0.0) -> None:
    """Stop a throwaway server (fast: its connections are cut), wait `down_s`, and start it again on the
    same port and data, as a database restart would (to test that clients survive one)."""
    command = _SERVERS[url]
    log = Path(command[command.index("-l") + 1])
    _run([*command, "-m", "fast", "stop"], log)
    time.sleep(down_s)
    _run([*command, "start"], log)


@contextmanager
def throwaway_server():
    """Start a server (trust authentication, loopback only, a fresh data folder) and yield its URL;
    stop it and delete the folder afterwards. As root the server runs as user postgres."""
    reason = missing_reason()
    if reason:
        raise RuntimeError(reason)
    bin_dir, port = server_bin(), free_port()
    folder = Path(tempfile.mkdtemp(prefix="ppc_gym_pg_"))
    as_user = []
    if os.geteuid() == 0:  # the server refuses to run as root
        shutil.chown(folder, "postgres")
        as_user = ["runuser", "-u", "postgres", "--"]
    data, log = folder / "data", folder / "server.log"
    try:
        _run([*as_user, str(bin_dir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres"], log)
        pg_ctl = [  # `restart` reuses it
            *as_user,
            str(bin_dir / "pg_ctl"),
            "-D",
            str(data),
            "-l",
            str(log),
            "-w",
            "-o",
            f"-p {port} -k {folder} -c listen_addresses=127.0.0.1 -c max_connections=200 {NO_FLUSH}",
        ]
        _run([*pg_ctl, "start"], log)
        url = f"postgresql://postgres@127.0.0.1:{port}/postgres"
        _SERVERS[url] = pg_ctl
        try:
            yield url
        finally:
            _SERVERS.pop(url, None)
            subprocess.run(
                [*as_user, str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"],
                capture_output=True,
                cwd="/",
            )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
