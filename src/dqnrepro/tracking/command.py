"""The tracking command line, ``python -m dqnrepro.tracking``: ``import`` sends an unsent.json to its
store (``unsent.import_unsent``); ``serve`` runs the MLflow UI, or with ``--shared`` a tracking server,
over a database store (``make ui``, ``make server``).

    main(argv)                          the command; a ConfigError is one line and exit status 2
    serve_command(store, port, shared)  the ``mlflow ui`` / ``mlflow server`` command over a checked store
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from dqnrepro.errors import ConfigError
from dqnrepro.tracking.opening import check_local_store, check_mlflow_schema
from dqnrepro.tracking.store import local_artifact_root
from dqnrepro.tracking.unsent import import_unsent
from dqnrepro.uris import parse_store


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m dqnrepro.tracking")
    sub = parser.add_subparsers(dest="command", required=True)
    imp = sub.add_parser("import", help="send a file of unsent metrics (written during an outage) to MLflow")
    imp.add_argument("file", type=Path)
    imp.add_argument("--tracking-uri", default=None, help="default: the URI the file was meant for")
    serve = sub.add_parser("serve", help="the MLflow UI (or, --shared, a tracking server) on 127.0.0.1")
    serve.add_argument("--store", required=True)
    serve.add_argument("--port", required=True)
    serve.add_argument("--shared", action="store_true", help="mlflow server (serving artifacts), not ui")
    args = parser.parse_args(argv)
    try:
        if args.command == "serve":
            os.execv(*serve_command(args.store, args.port, args.shared))
        print(f"sent {import_unsent(args.file, args.tracking_uri)} metric points")
    except ConfigError as err:
        print(f"dqnrepro: {err}", file=sys.stderr)
        sys.exit(2)


def serve_command(store_text: str, port: str, shared: bool) -> tuple[str, list[str]]:
    """The ``mlflow ui`` / ``mlflow server`` command over a database store (``make ui``, ``make server``):
    the store parsed and checked as training checks it, its artifacts beside an SQLite file as training
    puts them, bound to 127.0.0.1, the server's job execution off."""
    store = parse_store(store_text, "STORE")
    if store.scheme in ("http", "https"):
        raise ConfigError(
            f"STORE is the MLflow server {store.shown}: open it in a browser, or give "
            "STORE=sqlite:///<path>/mlflow.db to serve that database"
        )
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(f"PORT ({port[:40]!r}) is not a port number in 1-65535")
    check_local_store(store.uri)
    check_mlflow_schema(store.uri)
    artifacts = local_artifact_root(store.uri) or str(Path.cwd().resolve() / "mlartifacts")
    mlflow = str(Path(sys.executable).parent / "mlflow")
    where = ["--host", "127.0.0.1", "--port", port, "--workers", "1"]
    os.environ["MLFLOW_SERVER_ENABLE_JOB_EXECUTION"] = "false"
    command, artifact_flag = (
        ("server", "--artifacts-destination") if shared else ("ui", "--default-artifact-root")
    )
    return mlflow, [mlflow, command, "--backend-store-uri", store.uri, artifact_flag, artifacts, *where]
