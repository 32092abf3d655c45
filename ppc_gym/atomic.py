"""Writes that are never seen half done: a file or a folder is complete or it is not there.

Everything is written to a temporary sibling (same folder, so the same file system) and renamed
into place with `os.replace`, which POSIX makes atomic. A process killed mid-write leaves at most
a hidden sibling named `.NAME.tmp-*`, which readers skip (`is_leftover`).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from ppc_gym import interrupts

TMP_MARK = ".tmp-"  # hidden temporary siblings: .NAME.tmp-XXXX


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# mkstemp/mkdtemp make private (0600/0700) entries; results get the modes a plain open/mkdir gives
_FILE_MODE, _DIR_MODE = 0o666 & ~_umask(), 0o777 & ~_umask()


def is_leftover(path: str | Path) -> bool:
    """True for a temporary sibling left by an interrupted write (never a result)."""
    name = Path(path).name
    return name.startswith(".") and TMP_MARK in name


def _fsync_dir(folder: Path) -> None:
    # the rename itself must reach the disk, not only the file's bytes
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", **open_kwargs):
    """Open a temporary sibling of `path` for writing; on a clean exit it replaces `path`.
    On any exception (KeyboardInterrupt included) the sibling is removed and `path` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}{TMP_MARK}", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        interrupts.check()  # a Ctrl-C or SIGTERM that a library swallowed: no complete-looking file
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:  # a write or fsync (a full disk): name the file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    _fsync_dir(path.parent)


def write_text(path: str | Path, text: str) -> Path:
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return Path(path)


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """fig.savefig, atomically (the format comes from the final name's suffix)."""
    path = Path(path)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=path.suffix.lstrip(".") or "png", **kwargs)
    return path


def save_npz(path: str | Path, **arrays) -> Path:
    """An .npz of the arrays (np.load reads it as any), atomically. Flags and counts are deflated (a run's
    bool arrays shrink 50-fold); floats are stored as they are: their low bits are noise, deflate saved 26 %
    of a Case 1 trace and took 97 % of its write time (0.03-0.06 s of a 0.1 s run)."""
    import zipfile

    import numpy as np

    with atomic_write(path, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for name, value in arrays.items():
            value = np.asanyarray(value)
            member = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            member.compress_type = zipfile.ZIP_STORED if value.dtype.kind in "fc" else zipfile.ZIP_DEFLATED
            with z.open(member, "w", force_zip64=True) as out:
                np.lib.format.write_array(out, value)
    return Path(path)


@contextlib.contextmanager
def atomic_dir(path: str | Path):
    """Yield a temporary sibling folder to fill; on a clean exit it takes the place of `path`
    (an existing `path` is replaced: moved aside, then removed). On any exception the temporary
    folder is removed, so `path` holds the old results or nothing, never a half-written set."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}{TMP_MARK}", dir=path.parent))
    try:
        os.chmod(tmp, _DIR_MODE)
        yield tmp
        interrupts.check()  # a Ctrl-C or SIGTERM that a library swallowed: no complete-looking folder
        _replace_dir(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _replace_dir(new: Path, path: Path) -> None:
    if not path.exists():
        os.replace(new, path)
    else:  # a folder cannot replace a non-empty one in one rename: move the old one aside first
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}{TMP_MARK}old-", dir=path.parent))
        os.replace(path, old / path.name)
        os.replace(new, path)
        shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(path.parent)


def check_writable(path: str | Path, what: str = "--out") -> Path:
    """Fail before any work when `path` cannot become a folder of results: it is a file, or its
    nearest existing ancestor cannot be written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} must be a folder, got {str(path)!r}, which is an existing file")
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{what} {str(path)!r} cannot be created: {str(probe)!r} is a file")
    try:  # a real write: os.access says yes to root on a read-only mount
        fd, tmp = tempfile.mkstemp(prefix=f".probe{TMP_MARK}", dir=probe)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ValueError(f"{what} {str(path)!r} is not writable ({str(probe)!r}: {exc.strerror})") from None
    return path


class InUse(ValueError):
    """A folder of results that another live process is writing (see `claim`)."""


def lock_path(path: str | Path) -> Path:
    """The lock file of a folder of results: a hidden sibling, `.NAME.tmp-lock` (named as a leftover, so that
    readers skip one a SIGKILLed holder left)."""
    path = Path(path)
    return path.parent / f".{path.name}{TMP_MARK}lock"


def _holder(owner: Path) -> str:
    import time

    for _ in range(20):  # the holder writes its record just after it takes the lock
        try:
            record = json.loads(owner.read_text())
            return f"pid {record['pid']}: {record['command']}"
        except (OSError, ValueError, KeyError, TypeError):
            time.sleep(0.05)
    return "pid unknown"


@contextlib.contextmanager
def claim(path: str | Path, what: str = "--out"):
    """Hold `path` for the block: an exclusive lock (filelock) on `.NAME.tmp-lock` beside it, taken without
    waiting. A second process claiming the same folder meanwhile gets `InUse` at once, naming the pid
    (and command line) of the holder, which `.NAME.tmp-lock.pid` records; nothing it would write is lost to
    the other. When the block ends, however it ends, both files are removed and the lock released (a
    killed holder's lock is released by the kernel; its stale files are taken over by the next)."""
    from filelock import FileLock, Timeout

    path = Path(path)
    lock = lock_path(path)
    lock.parent.mkdir(parents=True, exist_ok=True)
    owner = lock.with_name(lock.name + ".pid")
    held = FileLock(str(lock))
    try:
        held.acquire(timeout=0)
        if not _holds_the_file(held, lock):  # a lock on a file its holder had just removed: not ours
            held.release()
            raise Timeout(str(lock))
    except Timeout:
        raise InUse(
            f"{what} {str(path)!r} is being written by another process ({_holder(owner)}); "
            "wait for it to finish, or give another folder"
        ) from None
    try:
        command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv and sys.argv[0] else "python"
        write_text(owner, json.dumps({"pid": os.getpid(), "command": command}))
        yield path
    finally:
        with contextlib.suppress(OSError):  # removed while still locked: whoever opened it before fails above
            owner.unlink()
            lock.unlink()
        held.release()


def _holds_the_file(held, lock: Path) -> bool:
    """Whether the descriptor `held` locked is still the file at `lock` (not one a holder removed)."""
    fd = getattr(getattr(held, "_context", None), "lock_file_fd", None)
    if fd is None:
        return True  # this filelock does not say; the window is a few microseconds wide
    try:
        return os.path.samestat(os.fstat(fd), os.stat(lock))
    except OSError:
        return False
