"""Files a job writes: atomically (a kill mid-write keeps the old file), never through a planted link.

The lowest layer with ``config`` and ``errors``: no torch, no MLflow, so the tracker's own process can
save ``unsent.json`` without importing either.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: Path, write: Callable[[Path], Any], durable: bool = False) -> Path:
    """``write(tmp)`` into a fresh temporary file beside ``path``, then rename it over ``path``: a kill
    mid-write keeps the old file, and a symlink planted at ``path`` is replaced, never followed.
    ``durable``: fsync the file and its folder (checkpoints), so a crash of the machine keeps it too."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_temporary(path)
    try:
        write(Path(tmp))
        if durable:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
        if durable:
            folder = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(folder)
            finally:
                os.close(folder)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _new_temporary(path: Path) -> str:
    """A new empty file beside ``path`` (O_EXCL: never an existing file or link), with the permissions
    the user's umask gives (tempfile.mkstemp's are 0600, which would hide a job's files from its group)."""
    while True:
        tmp = str(path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            return tmp
        except FileExistsError:
            continue


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


JOB_IN_FOLDER = "a job is running in its folder now (it holds the folder's lock)"


def _lock_dir() -> Path:
    """This user's folder of job locks (the temporary folder's, 0700): no lock file lands in a job's
    folder, whose files a refused job must leave as they were."""
    import tempfile

    folder = Path(tempfile.gettempdir()) / f"dqnrepro-locks-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    return folder


class JobLock:
    """One job at a time for a thing (a job's folder, an MLflow run): an exclusive OS lock (``flock``) on
    a file named by the thing's key, held from ``acquire`` until ``release`` or the process's end. The
    kernel drops it when the process ends, however it ends (SIGKILL, a crash), so a stopped job never
    leaves a lock for the next one to trip on; the empty file that stays behind locks nothing."""

    def __init__(self, key: str) -> None:
        import hashlib

        self.key = key
        self.path = _lock_dir() / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.lock"
        self.fd: int | None = None

    @classmethod
    def for_folder(cls, folder: Path) -> JobLock:
        return cls(f"folder:{os.path.realpath(folder)}")  # the folder however it is spelled or linked to

    @classmethod
    def for_run(cls, tracking_uri: str, run_id: str) -> JobLock:
        return cls(f"run:{tracking_uri}:{run_id}")

    def acquire(self) -> bool:
        """Take the lock if no other job holds it (never waits); False when one does."""
        import fcntl

        if self.fd is not None:
            return True
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False
        self.fd = fd
        return True

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing the file drops the lock
            self.fd = None

    def __del__(self) -> None:  # a job given up before it ran (a refusal while preparing) frees its hold
        self.release()

    def held_elsewhere(self) -> bool:
        """Does another open file (another job) hold this lock now?"""
        if self.fd is not None:
            return False
        if self.acquire():
            self.release()
            return False
        return True
