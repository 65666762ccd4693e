"""MLflow tracking: one run per agent, metrics buffered and written in batches.

The default store is MLflow 3's own default, a SQLite database ``mlflow.db`` in the folder the
command runs from, given as an absolute URI so a plain ``mlflow ui`` there shows it.
``MLFLOW_TRACKING_URI`` wins over the config's ``tracking_uri``.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

from mlflow.entities import Metric, Param, RunTag
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient

from dqnrepro.config import ConfigError

PARAM_VALUE_LIMIT = 6000  # MLflow's cap; longer values would be cut silently
TRUNCATION_MARKER = "...[truncated]"
METRICS_PER_BATCH = 1000  # log_batch limits
PARAMS_PER_BATCH = 100
T = TypeVar("T")


def resolve_tracking_uri(config_uri: str | None, cwd: Path | None = None) -> str:
    """MLFLOW_TRACKING_URI, else the config's URI, else sqlite:///<cwd>/mlflow.db; paths made absolute."""
    uri = os.environ.get("MLFLOW_TRACKING_URI") or config_uri
    base = (cwd or Path.cwd()).resolve()
    if not uri:
        return f"sqlite:///{base / 'mlflow.db'}"
    if uri.startswith("sqlite:///"):
        path = Path(uri[len("sqlite:///") :])
        return f"sqlite:///{path if path.is_absolute() else (base / path).resolve()}"
    return uri


@contextlib.contextmanager
def store_creation_lock(tracking_uri: str) -> Iterator[None]:
    """Hold an exclusive lock beside a local SQLite store while it may be created.

    MLflow builds a fresh database's schema on first use, and several processes doing so at once
    break it in assorted ways ("table ... already exists", alembic row mismatches, "duplicate column
    name"), as parallel jobs on a new store do. The lock (``<db>.lock``, flock) lets one process build
    it while the others wait; other URIs need none.
    """
    if not tracking_uri.startswith("sqlite:///"):
        yield
        return
    db = Path(tracking_uri[len("sqlite:///") :])
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def local_artifact_root(tracking_uri: str) -> str | None:
    """Artifacts of a local SQLite store go to ``mlartifacts/`` beside the database (not ``./mlruns``)."""
    if tracking_uri.startswith("sqlite:///"):
        return str(Path(tracking_uri[len("sqlite:///") :]).parent / "mlartifacts")
    return None


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested config -> ``{"agent.gamma": "0.99", ...}``, values cut to MLflow's limit with a marker."""
    out: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out.update(flatten(value, f"{name}."))
        else:
            text = str(value)
            if len(text) > PARAM_VALUE_LIMIT:
                text = text[: PARAM_VALUE_LIMIT - len(TRUNCATION_MARKER)] + TRUNCATION_MARKER
            out[name] = text
    return out


def git_state() -> dict[str, str]:
    """The source's commit and whether it had uncommitted changes (tags git_commit, git_dirty)."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if head.returncode != 0:
            return {"git_commit": "unknown"}
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return {"git_commit": head.stdout.strip(), "git_dirty": str(bool(status.stdout.strip())).lower()}
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": "unknown"}


LOCKED_RETRIES = 8


def with_retry(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """Call an MLflow write, retrying when SQLite reports the database locked by a parallel job.

    MLflow already waits 20 s on a busy SQLite database per session; this covers the rest with
    exponential backoff rather than losing the write.
    """
    delay = 0.2
    for attempt in range(LOCKED_RETRIES):
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # MlflowException or SQLAlchemy's OperationalError, depending on the call
            if "database is locked" not in str(err) or attempt == LOCKED_RETRIES - 1:
                raise
            time.sleep(delay)
            delay = min(delay * 2, 10.0)
    raise AssertionError("unreachable")


def _chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


def is_outage(err: Exception) -> bool:
    """An error a tracking server's absence causes (connection refused, timeouts, 5xx), not a bad request."""
    text = f"{type(err).__name__}: {err}"
    bad_request = (
        "INVALID_PARAMETER_VALUE",
        "RESOURCE_DOES_NOT_EXIST",
        "RESOURCE_ALREADY_EXISTS",
        "BAD_REQUEST",
    )
    return not any(code in text for code in bad_request)


class Tracker:
    """Runs of one population: ``runs[k]`` is agent k's MLflow run id.

    Writes are batched. When a tracking server stops answering mid-run, training goes on: metrics,
    tags, artifacts and run ends wait in memory and are retried at every flush, in order, until the
    server is back. Whatever is still unsent when training ends (after ``give_up_after_s`` more
    seconds of retrying) is written to ``unsent.json`` in the output folder, with the command that
    imports it (``python -m dqnrepro.tracking import <file>``).
    """

    def __init__(
        self,
        tracking_uri: str,
        experiment_name: str,
        flush_every_s: float = 10.0,
        give_up_after_s: float = 60.0,
    ) -> None:
        self.tracking_uri = tracking_uri
        if tracking_uri.startswith("http"):
            # MLflow's own retries would block the loop for minutes per call during an outage;
            # the tracker retries at every flush instead.
            os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
            os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
        try:
            with store_creation_lock(tracking_uri):  # the first use builds a fresh store's schema
                self.client = MlflowClient(tracking_uri=tracking_uri)
                self.experiment_id = self._get_or_create_experiment(experiment_name)
        except Exception as err:
            if not is_outage(err):
                raise
            raise ConfigError(
                f"tracking_uri ({tracking_uri!r}) cannot be reached ({type(err).__name__}: "
                f"{str(err)[:160]}): start the server, fix the URI, or leave tracking_uri unset for the "
                "local mlflow.db"
            ) from None
        self.flush_every_s = flush_every_s
        self.give_up_after_s = give_up_after_s
        self.runs: list[str] = []
        self._pending: dict[str, list[Metric]] = {}
        self._deferred: list[tuple[Callable[..., Any], tuple]] = []  # tags, artifacts, run ends, in order
        self._floor: dict[tuple[str, str], int] = {}  # (run, key) -> last step already stored (resume)
        self.outage_since: float | None = None
        self._last_flush = time.monotonic()

    def _get_or_create_experiment(self, name: str) -> str:
        found = self.client.get_experiment_by_name(name)
        if found is not None:
            return found.experiment_id
        try:
            return self.client.create_experiment(
                name, artifact_location=local_artifact_root(self.tracking_uri)
            )
        except MlflowException:  # created meanwhile by a parallel job
            found = self.client.get_experiment_by_name(name)
            if found is None:
                raise
            return found.experiment_id

    def start_runs(
        self, run_names: list[str], tags: list[dict[str, str]], params: dict[str, str]
    ) -> list[str]:
        param_list = [Param(k, v) for k, v in params.items()]
        for name, run_tags in zip(run_names, tags, strict=True):
            run = with_retry(self.client.create_run, self.experiment_id, run_name=name, tags=run_tags)
            self.runs.append(run.info.run_id)
            self._pending[run.info.run_id] = []
            for chunk in _chunks(param_list, PARAMS_PER_BATCH):
                with_retry(self.client.log_batch, run.info.run_id, params=chunk)
        return self.runs

    def attach(self, run_ids: list[str], reopen: list[int]) -> None:
        """Continue existing runs (a resumed population): agents ``reopen`` go back to RUNNING, and for
        each of their metrics the steps already stored are not logged again."""
        self.runs = list(run_ids)
        self._pending = {run_id: [] for run_id in self.runs}
        for k in reopen:
            run_id = self.runs[k]
            try:
                run = self.client.get_run(run_id)
            except MlflowException as err:
                raise ConfigError(
                    f"resume: run {run_id} of the checkpoint is not in {self.tracking_uri} "
                    f"({str(err)[:120]}); resume with the tracking_uri the run was logged to"
                ) from None
            for key in run.data.metrics:
                steps = [m.step for m in self.client.get_metric_history(run_id, key)]
                if steps:
                    self._floor[(run_id, key)] = max(steps)
            with_retry(self.client.update_run, run_id, "RUNNING")
            if "status_reason" in run.data.tags:  # why it stopped no longer holds
                with_retry(self.client.delete_tag, run_id, "status_reason")

    def log_metrics(self, agent: int, metrics: Mapping[str, float], step: int) -> None:
        now = int(time.time() * 1000)
        run_id = self.runs[agent]
        pending = self._pending[run_id]
        if self._floor:  # resumed: what the killed process had already stored is not logged twice
            metrics = {k: v for k, v in metrics.items() if step > self._floor.get((run_id, k), -1)}
        pending.extend(Metric(k, float(v), now, int(step)) for k, v in metrics.items())

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> bool:
        """Send what is pending; True if everything went. During an outage, keep it for the next try."""
        self._last_flush = time.monotonic()
        try:
            for run_id, pending in self._pending.items():
                while pending:
                    chunk = pending[:METRICS_PER_BATCH]
                    with_retry(self.client.log_batch, run_id, metrics=chunk)
                    del pending[: len(chunk)]
            while self._deferred:
                fn, args = self._deferred[0]
                fn(*args)
                self._deferred.pop(0)
        except Exception as err:
            if not is_outage(err):
                raise
            if self.outage_since is None:
                self.outage_since = time.monotonic()
                print(
                    f"dqnrepro: tracking server unreachable ({str(err)[:120]}); training goes on, "
                    "metrics are kept and retried",
                    file=sys.stderr,
                )
            return False
        if self.outage_since is not None:
            print(
                f"dqnrepro: tracking server back after {time.monotonic() - self.outage_since:.0f} s; "
                "the buffered metrics were sent",
                file=sys.stderr,
            )
            self.outage_since = None
        return True

    def _write(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run an MLflow write now, or after the pending metrics and writes if any are waiting."""
        self._deferred.append((fn, args))
        if self.outage_since is None:
            self.flush()

    def set_tags(self, agent: int, tags: Mapping[str, str]) -> None:
        self._write(self._log_tags, self.runs[agent], {k: str(v) for k, v in tags.items()})

    def _log_tags(self, run_id: str, tags: dict[str, str]) -> None:
        with_retry(self.client.log_batch, run_id, tags=[RunTag(k, v) for k, v in tags.items()])

    def log_artifact(self, agent: int, path: Path, artifact_path: str | None = None) -> None:
        self._write(self.client.log_artifact, self.runs[agent], str(path), artifact_path)

    def end_run(self, agent: int, status: str = "FINISHED", reason: str | None = None) -> None:
        run_id = self.runs[agent]
        if reason:
            self._write(with_retry, self.client.set_tag, run_id, "status_reason", reason[:PARAM_VALUE_LIMIT])
        self._write(with_retry, self.client.set_terminated, run_id, status)

    def close(self, unsent_path: Path) -> Path | None:
        """Training is over: retry for up to ``give_up_after_s`` seconds, then save what is left."""
        deadline = time.monotonic() + self.give_up_after_s
        while not self.flush():
            if time.monotonic() > deadline:
                return self._save_unsent(unsent_path)
            time.sleep(min(2.0, self.give_up_after_s / 10 or 0.1))
        return None

    def _save_unsent(self, path: Path) -> Path:
        record: dict[str, Any] = {"tracking_uri": self.tracking_uri, "runs": {}}
        for run_id, pending in self._pending.items():
            record["runs"][run_id] = {"metrics": [[m.key, m.value, m.timestamp, m.step] for m in pending]}
        for fn, args in self._deferred:
            name = getattr(fn, "__name__", "")
            if fn is self._log_tags:
                record["runs"].setdefault(args[0], {}).setdefault("tags", {}).update(args[1])
            elif fn is with_retry and getattr(args[0], "__name__", "") == "set_tag":
                record["runs"].setdefault(args[1], {}).setdefault("tags", {})[args[2]] = args[3]
            elif fn is with_retry and getattr(args[0], "__name__", "") == "set_terminated":
                record["runs"].setdefault(args[1], {})["status"] = args[2]
            elif name == "log_artifact":
                record["runs"].setdefault(args[0], {}).setdefault("artifacts", []).append([args[1], args[2]])
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record))
        print(
            f"dqnrepro: the tracking server at {self.tracking_uri} did not come back; what it did not get "
            f"is in {path}. Import it once the server is up:\n  python -m dqnrepro.tracking import {path}",
            file=sys.stderr,
        )
        return path

    def run_url(self, agent: int) -> str:
        run_id = self.runs[agent]
        if self.tracking_uri.startswith("http"):
            return f"{self.tracking_uri.rstrip('/')}/#/experiments/{self.experiment_id}/runs/{run_id}"
        return f"run {run_id} (experiment {self.experiment_id})"


def import_unsent(path: Path, tracking_uri: str | None = None) -> int:
    """Send a file written by ``Tracker`` during an outage to the tracking server; returns points sent."""
    record = json.loads(Path(path).read_text())
    client = MlflowClient(tracking_uri=tracking_uri or record["tracking_uri"])
    sent = 0
    for run_id, run in record["runs"].items():
        metrics = [Metric(k, float(v), int(t), int(s)) for k, v, t, s in run.get("metrics", [])]
        for chunk in _chunks(metrics, METRICS_PER_BATCH):
            client.log_batch(run_id, metrics=chunk)
            sent += len(chunk)
        if run.get("tags"):
            client.log_batch(run_id, tags=[RunTag(k, str(v)) for k, v in run["tags"].items()])
        for local, artifact_path in run.get("artifacts", []):
            client.log_artifact(run_id, local, artifact_path)
        if run.get("status"):
            client.set_terminated(run_id, run["status"])
    return sent


class NullTracker(Tracker):
    """Tracker's interface with nothing written (``logging.mlflow=false``): what tracking costs is
    measured against this."""

    def __init__(
        self, tracking_uri: str = "none", experiment_name: str = "", flush_every_s: float = 0
    ) -> None:
        self.tracking_uri = "none (logging.mlflow=false)"
        self.experiment_id = ""
        self.runs = []

    def start_runs(self, run_names, tags, params) -> list[str]:
        self.runs = [f"offline-{k}" for k in range(len(run_names))]
        return self.runs

    def log_metrics(self, agent, metrics, step) -> None:
        pass

    def maybe_flush(self) -> None:
        pass

    def set_tags(self, agent, tags) -> None:
        pass

    def log_artifact(self, agent, path, artifact_path=None) -> None:
        pass

    def end_run(self, agent, status="FINISHED", reason=None) -> None:
        pass

    def attach(self, run_ids, reopen) -> None:
        self.runs = list(run_ids)

    def flush(self) -> bool:
        return True

    def close(self, unsent_path) -> None:
        return None


def main(argv: list[str] | None = None) -> None:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m dqnrepro.tracking")
    sub = parser.add_subparsers(dest="command", required=True)
    imp = sub.add_parser("import", help="send a file of unsent metrics (written during an outage) to MLflow")
    imp.add_argument("file", type=Path)
    imp.add_argument("--tracking-uri", default=None, help="default: the URI the file was meant for")
    args = parser.parse_args(argv)
    print(f"sent {import_unsent(args.file, args.tracking_uri)} metric points")


if __name__ == "__main__":
    main()
