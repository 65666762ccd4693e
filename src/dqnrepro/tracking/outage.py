"""A store that fails, said for what it is: a SQLite store another process holds locked is waited for,
an outage (a server away, a local store locked, full or read-only for a while) is told from a bad
request, and each error is named with what to do about it.

    with_retry(fn, *args, patience_s)  an MLflow write, retried while SQLite says the database is locked
    LOCKED_WAIT_S                      how long a write waits for a store another process holds locked
    is_outage(err)                     an error worth waiting out mid-run, not a bad request
    STORE_PROBLEMS                     a local store's errors: their markers and what to do about each
    store_error(uri, err, doing)       a tracking error as a ConfigError saying its kind and the fix
    store_away(uri, err)               why a store stopped taking writes mid-run, in one line
    quiet_locked_store_errors()        MLflow's tracebacks of those errors dropped (they are said in one line)

``_first_line`` (an error's first line, its credentials removed) is the package's own: the tracker
quotes errors with it too.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, TypeVar

from dqnrepro.errors import ConfigError
from dqnrepro.tracking.store import sqlite_path
from dqnrepro.uris import credentials_removed

T = TypeVar("T")


LOCKED_WAIT_S = 60.0  # how long a write waits for a SQLite store another process holds locked


def with_retry(fn: Callable[..., T], *args: Any, patience_s: float = LOCKED_WAIT_S, **kwargs: Any) -> T:
    """Call an MLflow write, retrying for ``patience_s`` seconds when SQLite reports the database locked
    by another process (a parallel job, an open ``sqlite3`` shell).

    SQLite itself waits 5 s per statement on a locked database; this covers the rest with exponential
    backoff rather than losing the write.
    """
    deadline = time.monotonic() + patience_s
    delay = 0.2
    while True:
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # MlflowException or SQLAlchemy's OperationalError, depending on the call
            if "database is locked" not in str(err) or time.monotonic() + delay > deadline:
                raise
            time.sleep(delay)
            delay = min(delay * 2, 10.0)


class _NotAStoreProblem(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage() + (str(record.exc_info[1]) if record.exc_info else "")
        return not any(m in text for markers, _ in STORE_PROBLEMS.values() for m in markers)


def quiet_locked_store_errors() -> None:
    """MLflow logs every SQLite error (a "database is locked", a full disk) with its whole traceback; the
    tracker waits such a problem out and says it in one line (``store_away``, ``store_error``), so those
    records are dropped (once per process)."""
    log = logging.getLogger("mlflow.store.db.utils")
    if not any(isinstance(f, _NotAStoreProblem) for f in log.filters):
        log.addFilter(_NotAStoreProblem())


def is_outage(err: Exception) -> bool:
    """An error worth waiting out mid-run (a server away: connection refused, timeouts, 5xx; a local store
    locked, full or read-only for a while), not a bad request. At start-up, ``store_error`` says which."""
    text = f"{type(err).__name__}: {err}"
    bad_request = (
        "INVALID_PARAMETER_VALUE",
        "RESOURCE_DOES_NOT_EXIST",
        "RESOURCE_ALREADY_EXISTS",
        "BAD_REQUEST",
    )
    return not any(code in text for code in bad_request)


# What a local store's errors mean and what to do about each: (markers in the error, advice)
STORE_PROBLEMS = {
    "is locked by another process": (
        ("database is locked",),
        "wait for the job or program holding it (`fuser <the .db file>` names it), or give another "
        "tracking_uri",
    ),
    "is not an SQLite database, or is damaged": (
        ("file is not a database", "database disk image is malformed", "not an SQLite database"),
        "point tracking_uri at another file (a new name starts an empty store); keep the damaged one "
        "for recovery (`sqlite3 <file> .recover`) rather than deleting it",
    ),
    "is read-only": (
        ("readonly database", "Read-only file system", "Permission denied"),
        "make it writable, or give a tracking_uri in a folder you can write",
    ),
    "has no space left": (
        ("database or disk is full", "No space left on device"),
        "free space on its disk, or give a tracking_uri on another disk",
    ),
    "cannot be opened": (
        ("unable to open database file",),
        "check that its folder exists and can be written, or give another tracking_uri",
    ),
}


def store_error(tracking_uri: str, err: BaseException, doing: str) -> ConfigError:
    """A tracking error as a ConfigError saying what kind it is and what to do about it."""
    text = f"{type(err).__name__}: {err}"
    for problem, (markers, advice) in STORE_PROBLEMS.items():
        if any(marker in text for marker in markers):
            return ConfigError(
                f"tracking_uri ({tracking_uri!r}) {problem} ({doing}: {_first_line(text)}): {advice}"
            )
    if isinstance(err, Exception) and is_outage(err) and not sqlite_path(tracking_uri):
        return ConfigError(
            f"tracking_uri ({tracking_uri!r}) cannot be reached ({doing}: {_first_line(text)}): start the "
            "server, fix the URI, or leave tracking_uri unset for the local mlflow.db"
        )
    return ConfigError(f"tracking_uri ({tracking_uri!r}): {doing} failed: {_first_line(text)}")


def store_away(tracking_uri: str, err: BaseException) -> str:
    """Why a store stopped taking writes mid-run, in the words of what it is: a local store's own problem
    (full, read-only, locked) with what to do, or a server that does not answer."""
    text = f"{type(err).__name__}: {err}"
    for problem, (markers, advice) in STORE_PROBLEMS.items():
        if any(marker in text for marker in markers):
            return f"the store {tracking_uri} {problem} ({advice})"
    if sqlite_path(tracking_uri):
        return f"the store {tracking_uri} failed a write ({_first_line(text)[:120]})"
    return f"tracking server unreachable ({_first_line(text)[:120]})"


def _first_line(text: str) -> str:
    text = credentials_removed(text)  # MLflow's errors quote the URL they asked
    return text.strip().splitlines()[0][:200] if text.strip() else text
