"""A store made safe to open, before MLflow touches it: MLflow spends minutes retrying a database it
cannot open, builds its schema over whatever file it is given, and breaks a fresh store's schema when
several processes build it at once. The checks and the lock here come first.

    check_local_store(uri)              a local SQLite file is a database and its folder can be written
    check_mlflow_schema(uri)            an SQLite file with tables holds MLflow's (another program's: refused)
    store_creation_lock(uri)            the lock beside a local store while its schema may be built
    prepare_store(uri)                  a store ready before several jobs open it at once (schema built once)
    check_existing_store(uri, missing)  a store that must exist already (an import's, an evaluation's)
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from dqnrepro.errors import ConfigError
from dqnrepro.tracking.outage import store_error, with_retry
from dqnrepro.tracking.store import sqlite_path
from dqnrepro.uris import MLFLOW_TABLES, check_sqlite_owner, check_store_scheme, without_credentials


@contextlib.contextmanager
def store_creation_lock(tracking_uri: str) -> Iterator[None]:
    """Hold an exclusive lock beside a local SQLite store while it may be created.

    MLflow builds a fresh database's schema on first use, and several processes doing so at once
    break it in assorted ways ("table ... already exists", alembic row mismatches, "duplicate column
    name"), as parallel jobs on a new store do. The lock (``<db>.lock``, flock) lets one process build
    it while the others wait; other URIs need none.
    """
    db = sqlite_path(tracking_uri)
    if db is None:
        yield
        return
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


SQLITE_HEADER = b"SQLite format 3\x00"


def check_local_store(tracking_uri: str) -> None:
    """Before MLflow opens a local SQLite store: its file, if there is one, is an SQLite database, and
    its folder can be written (SQLite needs the folder for its journal). MLflow itself spends minutes
    retrying a database it cannot open, and builds its schema over whatever file it is given."""
    db = sqlite_path(tracking_uri)
    if db is None:
        return
    try:
        if db.exists():
            with open(db, "rb") as f:
                header = f.read(len(SQLITE_HEADER))
            if header and header != SQLITE_HEADER:
                raise OSError(f"{db} is not an SQLite database (it starts with {header[:8]!r})")
        db.parent.mkdir(parents=True, exist_ok=True)
        probe = db.parent / f".{db.name}.write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise store_error(tracking_uri, err, "opening the store") from None


def check_mlflow_schema(tracking_uri: str) -> None:
    """An SQLite file with tables and none of MLflow's is another application's database: refused,
    opened read-only to look (MLflow would write its 71 tables into it). A store another job is
    creating right now holds MLflow's tables or none, so it is never mistaken for one."""
    db = sqlite_path(tracking_uri)
    if db is None:
        return
    try:
        check_sqlite_owner(db, MLFLOW_TABLES, "tracking_uri", "MLflow")
    except OSError as err:
        if "locked" in str(err):  # another process writes it now: the store's own wait says so in time
            return
        raise


def prepare_store(tracking_uri: str) -> None:
    """Make a store ready before several jobs open it at once, with the training's checks (a local
    SQLite file must be new, empty or MLflow's; its schema built once, under the creation lock)."""
    from mlflow.tracking import MlflowClient

    check_local_store(tracking_uri)
    check_mlflow_schema(tracking_uri)
    try:
        with store_creation_lock(tracking_uri):
            with_retry(MlflowClient(tracking_uri=tracking_uri).search_experiments, max_results=1)
    except Exception as err:
        raise store_error(without_credentials(tracking_uri), err, "opening the store") from None


def check_existing_store(uri: str, missing: str) -> None:
    """A store that must exist already: an SQLite file must hold MLflow's tables, a file store's folder
    must exist (else ``missing``, formatted with the store ``shown``); a server is asked with the
    training's timeouts."""
    check_store_scheme(uri)
    shown = without_credentials(uri)
    db = sqlite_path(uri)
    if db is not None:
        if not db.is_file() or db.stat().st_size == 0:
            raise ConfigError(missing.format(shown=shown))
        check_local_store(uri)
        check_mlflow_schema(uri)
    elif "://" not in uri or uri.startswith("file:"):
        folder = Path(uri.removeprefix("file://"))
        if not folder.is_dir():
            raise ConfigError(missing.format(shown=shown))
    elif uri.startswith("http"):  # what the training does: no minutes of MLflow's own retries per call
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
