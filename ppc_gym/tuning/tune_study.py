"""A `ppc-gym tune` study's edges, the library side of its commands: the storage checked before any trial,
storage errors named in one line, Ctrl-C's tracebacks kept out of Optuna's log, and what a finished study
leaves (best_gains.yaml, tuning_curve.png, evaluation/). The search itself is `ppc_gym.tuning.optuna_tuner`."""

from __future__ import annotations

import json
import logging
from contextlib import contextmanager
from pathlib import Path

from ppc_gym.control.gain_sets import GainSet
from ppc_gym.design import HELD_OUT_PAYLOADS
from ppc_gym.plant.sim import PlantOptions
from ppc_gym.runs import compare
from ppc_gym.tasks import load_task
from ppc_gym.tuning.optuna import (
    best_trial,
    paper_trial,
    save_gain_set,
    spent_sim_s,
    study_settings,
    trial_counts,
    tuning_curve,
)


def check_storage_url(text: str) -> str:
    """An Optuna storage (journal:PATH or a database URL), checked before any trial: a journal's folder must
    exist; a URL must parse and name a known database kind (SQLAlchemy's own parser).

    Parameters
    ----------
    text : str
        ``journal:PATH``, ``sqlite:///FILE``, ``postgresql://USER@HOST:PORT/DB`` or another SQLAlchemy URL.

    Returns
    -------
    str
        `text` itself, once checked.

    Raises
    ------
    ValueError
        One line naming `text` and what is wrong with it.
    """
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import SQLAlchemyError

    if text.startswith("journal:"):
        path = Path(text[len("journal:") :]).expanduser().resolve()
        if not text[len("journal:") :] or not path.parent.is_dir() or path.is_dir():
            raise ValueError(f"journal:PATH needs a file in an existing folder, got {text!r}")
        if not _journal_like(path):
            raise ValueError(f"journal:PATH must be an Optuna journal (JSON lines), got {text!r}")
        return text

    try:
        url = make_url(text)
        url.get_dialect()  # an unknown database kind fails here
    except SQLAlchemyError:
        raise ValueError(f"expected a database URL such as sqlite:///study.db, got {text!r}") from None
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        path = Path(url.database).expanduser().resolve()
        if not path.parent.is_dir():
            raise ValueError(f"the SQLite file's folder {str(path.parent)!r} does not exist (in {text!r})")
        if path.is_dir() or (path.is_file() and path.stat().st_size and not _sqlite_like(path)):
            raise ValueError(f"expected a new or SQLite database file, got {text!r}")
    return text


def _journal_like(path: Path) -> bool:
    """A missing or empty file, or one whose first line is JSON (Optuna's journal is JSON lines)."""
    if not path.is_file():
        return True
    with open(path, "rb") as fh:
        first = fh.readline(1 << 20).strip()
    try:
        return not first or isinstance(json.loads(first), dict)
    except ValueError:
        return False


def _sqlite_like(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(16) == b"SQLite format 3\x00"


@contextmanager
def named_storage_errors(storage: str):
    """A study storage that cannot be opened or read (no server there, a broken database file: SQLAlchemy's
    errors, whose text runs over several lines) is a one-line ValueError naming it."""
    from sqlalchemy.exc import SQLAlchemyError

    try:
        yield
    except SQLAlchemyError as exc:
        reason = (str(getattr(exc, "orig", None) or exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ValueError(f"--storage {storage!r} cannot be used: {reason}") from None


class _InterruptWithoutTraceback(logging.Filter):
    """Drops the traceback of a log record about a KeyboardInterrupt (the record itself stays)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt):
            record.exc_info, record.exc_text = None, None
        return True


def quiet_interrupted_trials() -> None:
    """Optuna logs a trial ended by Ctrl-C with the KeyboardInterrupt's traceback, dozens of lines
    for what the one-line 'interrupted' message says; its log handler exists once optuna is imported."""
    import optuna  # noqa: F401

    for handler in logging.getLogger("optuna").handlers:
        if not any(isinstance(f, _InterruptWithoutTraceback) for f in handler.filters):
            handler.addFilter(_InterruptWithoutTraceback())


def evaluation_payloads(settings: dict) -> tuple[list[float], list[float]]:
    """A study's training payloads, and the comparison's held-out ones that the task's arm may carry: a tuned
    gain set is judged on payloads its search never ran too."""
    trained = sorted(float(p) for p in settings["payloads"])
    heaviest = load_task(settings["task"]).max_payload_kg
    return trained, [p for p in HELD_OUT_PAYLOADS if p <= heaviest and p not in trained]


def finish(study, best: GainSet, out: Path) -> dict:
    """What a finished study leaves in `out` first: best_gains.yaml and tuning_curve.png, from its completed
    trials only; the paper's trial is found by its user attribute.

    Parameters
    ----------
    study : optuna.Study
        A study made by `optuna_tuner.open_study` (or `search`, `join`).
    best : GainSet
        Its best gain set (`optuna_tuner.best_gains`).
    out : Path
        The folder written.

    Returns
    -------
    dict
        ``trial`` (the best), ``feasible``, ``paper`` (its trial or None), ``best_path``, ``counts`` (trials
        per state) and ``spent_sim_s``.
    """
    trial, feasible = best_trial(study)
    best_path = save_gain_set(best, out / "best_gains.yaml")
    tuning_curve(study, out / "tuning_curve.png")
    return {
        "trial": trial,
        "feasible": feasible,
        "paper": paper_trial(study),
        "best_path": best_path,
        "counts": trial_counts(study),
        "spent_sim_s": spent_sim_s(study),
    }


def evaluate(study, best_path: Path, options: PlantOptions | None, out: Path, seed: int) -> tuple:
    """The paper's gains and the study's best (`best_path`) on the training and the held-out payloads, one run
    folder each under out/evaluation/ (`runs.compare`).

    Parameters
    ----------
    study : optuna.Study
        The finished study (its settings name the task and the training payloads).
    best_path : Path
        Its best gain set's file (`finish`).
    options : PlantOptions or None
        The plant the evaluation runs on (None: the ideal one).
    out : Path
        The study's folder.
    seed : int
        Seed of the evaluation runs.

    Returns
    -------
    trained, held_out : list of float
        The payloads run, kg.
    rows : list of dict
        The runs' results.
    """
    settings = study_settings(study)
    trained, held_out = evaluation_payloads(settings)
    rows = compare(
        settings["task"], ["ppc", str(best_path)], trained + held_out, out / "evaluation", seed=seed, options=options
    )
    return trained, held_out, rows
