"""The study's storage: in memory, a journal file, an embedded SQLite file or a database server (PostgreSQL),
opened safely by many processes at once, with heartbeats that fail and retry a dead worker's trial."""

from __future__ import annotations

import contextlib
import random
import time
import warnings
from pathlib import Path


DEFAULT_HEARTBEAT_S = 10


MAX_RETRY = 3  # a trial whose worker died is rerun at most this often


SCHEMA_RETRIES = 5  # a fresh database's tables made by several processes at once: tries, with a short backoff


RECONNECT_RETRIES = 10  # a database restart during a search: retries of the trial loop, with a backoff up to 10 s


def open_storage(url: str | None, heartbeat_s: int | None = DEFAULT_HEARTBEAT_S):
    """None: in memory; 'journal:PATH': Optuna's journal file; else an SQLAlchemy URL (sqlite://,
    postgresql://, ...) with heartbeats, so a dead worker's trial is failed and retried.

    Safe to call from many processes at once on a fresh storage: a journal's or an SQLite file's
    creation is serialised by a file lock beside it, and a server's tables made by another process
    meanwhile (a unique violation on alembic_version or pg_type) are retried a few times. Connections
    are checked before use (pool_pre_ping), so one broken by a database restart is replaced."""
    import optuna

    if url is None:
        return None
    if url.startswith("journal:"):
        from optuna.storages.journal import JournalFileBackend

        path = url[len("journal:") :]
        with _schema_lock(path):
            return optuna.storages.JournalStorage(JournalFileBackend(path))
    if url.startswith(("postgresql://", "postgres://")):
        url = "postgresql+psycopg://" + url.split("://", 1)[1]  # psycopg 3 (the `postgres` extra)
    kwargs = {}
    if heartbeat_s:
        kwargs = {
            "heartbeat_interval": int(heartbeat_s),
            "grace_period": 3 * int(heartbeat_s),
            "heartbeat_stale_trial_callback": _retry_callback(),
        }
    lock = _schema_lock(_sqlite_file(url)) if url.startswith("sqlite") else contextlib.nullcontext()
    for attempt in range(SCHEMA_RETRIES):
        try:
            with lock, warnings.catch_warnings():  # heartbeats are flagged experimental
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return optuna.storages.RDBStorage(url, engine_kwargs={"pool_pre_ping": True}, **kwargs)
        except ModuleNotFoundError as exc:
            raise ValueError(
                f"storage {url!r} needs a database driver: {exc} (pip install 'ppc_gym[postgres]')"
            ) from None
        except Exception as exc:
            if attempt == SCHEMA_RETRIES - 1 or not _made_meanwhile(exc):
                raise
            time.sleep(0.05 * 2**attempt * (1 + random.random()))


# what a server says when another process created the same table, type or version row first
_SCHEMA_RACES = (
    "UNIQUE constraint failed: alembic_version",
    'duplicate key value violates unique constraint "pg_type_typname_nsp_index"',
    "duplicate key value violates unique constraint",
    "already exists",
    "database is locked",
)


def _made_meanwhile(exc: BaseException) -> bool:
    """Whether opening a fresh storage failed only because another process made its schema at the same time."""
    text = str(exc)
    return any(race in text for race in _SCHEMA_RACES)


def _sqlite_file(url: str) -> str | None:
    from sqlalchemy.engine import make_url

    database = make_url(url).database
    return None if not database or database == ":memory:" else database


def _schema_lock(path: str | None):
    """A file lock beside a storage file (its folder made first), held while the storage is opened."""
    if path is None:
        return contextlib.nullcontext()
    from filelock import FileLock

    Path(path).resolve().parent.mkdir(parents=True, exist_ok=True)
    return FileLock(f"{Path(path).resolve()}.open.lock")


def _retry_callback():
    """Optuna's retry of a trial failed by a stale heartbeat (RetryFailedTrialCallback before 4.9)."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)
