"""Which store a job's runs go to, spelled once. The default store is MLflow 3's own default, a SQLite
database ``mlflow.db`` in the folder the command runs from, given as an absolute URI so a plain
``mlflow ui`` there shows it. ``MLFLOW_TRACKING_URI`` wins over the config's ``tracking_uri``. Names
and paths only: nothing here opens a store (``opening`` checks one before MLflow does).

    resolve_tracking_uri(config_uri, cwd, key)  the store's canonical URI (MLFLOW_TRACKING_URI, the config's,
                                                the default)
    default_store_uri(cwd)                      sqlite:///<cwd>/mlflow.db, absolute
    sqlite_path(uri)                            a sqlite:/// URI's database file; None for any other store
    local_artifact_root(uri)                    a local SQLite store's artifacts: mlartifacts/ beside it
    redact_overrides(overrides)                 the command line as it may be logged (no URI password)
    where_to_look(uri, experiment_id)           the end of run's lines: the store, how to open it, its runs
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from dqnrepro.uris import parse_store, runs_view, without_credentials

SQLITE_PREFIX = "sqlite:///"


def sqlite_path(uri: str) -> Path | None:
    """The database file of a ``sqlite:///`` URI (as written: relative stays relative); None otherwise."""
    return Path(uri[len(SQLITE_PREFIX) :]) if uri.startswith(SQLITE_PREFIX) else None


def where_to_look(tracking_uri: str, experiment_id: str) -> list[str]:
    """The end of run's lines on the MLflow store: the store, how to open it, the runs view; or that
    nothing was logged (``logging.mlflow=false``: no experiment)."""
    if not experiment_id:
        return ["  MLflow: off (logging.mlflow=false), no run logged; the job's folder has its results"]
    lines = [f"  MLflow store: {tracking_uri} (experiment id {experiment_id})"]
    if sqlite_path(tracking_uri) is not None:
        mlflow = Path(sys.executable).parent / "mlflow"  # the virtualenv's, which works without activating it
        lines.append(f"  open it: {mlflow} ui --backend-store-uri {tracking_uri} --host 127.0.0.1")
    return [*lines, f"  its runs: {runs_view(tracking_uri, experiment_id)}"]


def redact_overrides(overrides: list[str]) -> list[str]:
    """The command line's overrides as they may be logged: a tracking_uri's credentials left out."""
    out = []
    for o in overrides:
        key, sep, value = o.partition("=")
        out.append(f"{key}={without_credentials(value)}" if sep and key.lstrip("+~") == "tracking_uri" else o)
    return out


def default_store_uri(cwd: Path | None = None) -> str:
    """MLflow 3's own default store, ``mlflow.db`` in the folder the command runs from, made absolute."""
    return f"{SQLITE_PREFIX}{(cwd or Path.cwd()).resolve() / 'mlflow.db'}"


def resolve_tracking_uri(config_uri: str | None, cwd: Path | None = None, key: str = "tracking_uri") -> str:
    """MLFLOW_TRACKING_URI, else the config's URI (``key``'s value), else sqlite:///<cwd>/mlflow.db: the
    store's canonical spelling (``uris.parse_store``: an SQLite store's real file)."""
    if os.environ.get("MLFLOW_TRACKING_URI"):
        return parse_store(os.environ["MLFLOW_TRACKING_URI"], "MLFLOW_TRACKING_URI", cwd).uri
    if not config_uri:
        return default_store_uri(cwd)
    return parse_store(config_uri, key, cwd).uri


def local_artifact_root(tracking_uri: str) -> str | None:
    """Artifacts of a local SQLite store go to ``mlartifacts/`` beside the database (not ``./mlruns``)."""
    db = sqlite_path(tracking_uri)
    return str(db.parent / "mlartifacts") if db is not None else None
