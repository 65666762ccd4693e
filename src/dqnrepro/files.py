"""Files a job writes: atomically (a kill mid-write keeps the old file), never through a planted link.

The lowest layer with ``config`` and ``errors``: no torch, no MLflow, so the tracker's own process can
save ``unsent.json`` without importing either.
"""

from __future__ import annotations

import contextlib
import os
import re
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


# --- files a user gives (a checkpoint, a policy, an unsent.json, a ledger): one way to open them
def check_user_file(path: Path, what: str, max_bytes: int | None = None) -> int:
    """``path`` (what ``what`` names) before it is read: a regular file (a FIFO would block the read, a
    device such as /dev/zero never end, a folder fail later with a raw error), of at most ``max_bytes``;
    refused naming it. Returns its size."""
    import stat

    from dqnrepro.errors import ConfigError

    try:
        found = os.stat(path)
    except OSError as err:
        raise ConfigError(f"{what} {str(path)!r} cannot be read ({err.strerror or err})") from None
    if not stat.S_ISREG(found.st_mode):
        mode = found.st_mode
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device"
        raise ConfigError(f"{what} {str(path)!r} is {kind}, not a regular file: give the file itself")
    if max_bytes is not None and found.st_size > max_bytes:
        raise ConfigError(
            f"{what} {str(path)!r} is {found.st_size / 2**20:.0f} MiB, more than the "
            f"{max_bytes / 2**20:.0f} MiB such a file holds: it is not read"
        )
    return found.st_size


def read_user_text(path: Path, what: str, max_bytes: int) -> str:
    """A user's text file, checked (``check_user_file``) and read to at most ``max_bytes``: opened
    non-blocking and checked again on the open file, so nothing swapped in after the check is read."""
    import stat

    from dqnrepro.errors import ConfigError

    check_user_file(path, what, max_bytes)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ConfigError(f"{what} {str(path)!r} is not a regular file: give the file itself")
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise ConfigError(f"{what} {str(path)!r} holds more than {max_bytes / 2**20:.0f} MiB: it is not read")
    return data.decode("utf-8", errors="replace")


def loads_json(text: str, what: str) -> Any:
    """JSON from a user's file, nested at most as deep as Python's parser allows (about 1,000 levels:
    deeper is refused at once, not a RecursionError traceback)."""
    import json

    from dqnrepro.errors import ConfigError

    try:
        return json.loads(text)
    except RecursionError:
        raise ConfigError(f"{what} is nested too deeply to be a file of dqnrepro's: it is not read") from None


TEMPORARY = re.compile(r"^\..+\.[0-9a-f]{12}\.tmp$")  # _new_temporary's names


def remove_temporaries(folder: Path) -> list[Path]:
    """The temp files ``atomic_write`` left in a job's folder (and its agents' folders) when its process
    was killed mid-write (SIGKILL: no ``finally`` runs). Called by the job that now holds the folder's
    lock: no other writer can be using them. Returns what was removed."""
    removed = []
    for place in (folder, *(p for p in folder.glob("seed*") if p.is_dir() and not p.is_symlink())):
        for path in place.iterdir():
            if TEMPORARY.match(path.name) and path.is_file() and not path.is_symlink():
                path.unlink(missing_ok=True)
                removed.append(path)
    return removed


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


JOB_IN_FOLDER = "a job is running in its folder now (it holds the folder's lock)"


LOCK_ROOT = Path("/tmp")  # fixed: a job's locks must not move with TMPDIR (two jobs, two temp folders)


def _lock_dir() -> Path:
    """This user's folder of job locks (``/tmp/dqnrepro-locks-<uid>``, 0700, whatever ``TMPDIR`` says): no
    lock file lands in a job's folder, whose files a refused job must leave as they were. Something
    planted at that path (a file, a link, another user's folder, one others may write) is refused."""
    import stat

    from dqnrepro.errors import ConfigError

    folder = LOCK_ROOT / f"dqnrepro-locks-{os.getuid()}"
    with contextlib.suppress(FileExistsError):
        folder.mkdir(mode=0o700)
    found = os.lstat(folder)
    mode = found.st_mode
    if not stat.S_ISDIR(mode) or found.st_uid != os.getuid() or mode & 0o077:
        if stat.S_ISLNK(mode) or not stat.S_ISDIR(mode):
            what = "a link" if stat.S_ISLNK(mode) else "not a folder"
        elif found.st_uid != os.getuid():
            what = f"owned by uid {found.st_uid}"
        else:
            what = f"open to others ({oct(mode & 0o777)})"
        raise ConfigError(
            f"the job lock folder {folder} is {what}: dqnrepro keeps its locks there and will not use it; "
            "remove it (or, if it is yours, chmod 700 it) and run again"
        )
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
        from dqnrepro.uris import parse_store

        return cls(f"run:{parse_store(tracking_uri).identity}:{run_id}")  # the store however it is spelled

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
