"""MLflow tracking: one run per agent, metrics buffered and written in batches.

The default store is MLflow 3's own default, a SQLite database ``mlflow.db`` in the folder the
command runs from, given as an absolute URI so a plain ``mlflow ui`` there shows it.
``MLFLOW_TRACKING_URI`` wins over the config's ``tracking_uri``.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from mlflow.entities import Metric, Param, RunTag
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient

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


class Tracker:
    """Runs of one population: ``runs[k]`` is agent k's MLflow run id."""

    def __init__(self, tracking_uri: str, experiment_name: str, flush_every_s: float = 10.0) -> None:
        self.tracking_uri = tracking_uri
        self.client = MlflowClient(tracking_uri=tracking_uri)
        self.experiment_id = self._get_or_create_experiment(experiment_name)
        self.flush_every_s = flush_every_s
        self.runs: list[str] = []
        self._pending: dict[str, list[Metric]] = {}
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

    def log_metrics(self, agent: int, metrics: Mapping[str, float], step: int) -> None:
        now = int(time.time() * 1000)
        pending = self._pending[self.runs[agent]]
        pending.extend(Metric(k, float(v), now, int(step)) for k, v in metrics.items())

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        for run_id, pending in self._pending.items():
            for chunk in _chunks(pending, METRICS_PER_BATCH):
                with_retry(self.client.log_batch, run_id, metrics=chunk)
            pending.clear()
        self._last_flush = time.monotonic()

    def set_tags(self, agent: int, tags: Mapping[str, str]) -> None:
        with_retry(self.client.log_batch, self.runs[agent], tags=[RunTag(k, str(v)) for k, v in tags.items()])

    def log_artifact(self, agent: int, path: Path, artifact_path: str | None = None) -> None:
        self.client.log_artifact(self.runs[agent], str(path), artifact_path)

    def end_run(self, agent: int, status: str = "FINISHED", reason: str | None = None) -> None:
        run_id = self.runs[agent]
        for chunk in _chunks(self._pending[run_id], METRICS_PER_BATCH):
            with_retry(self.client.log_batch, run_id, metrics=chunk)
        self._pending[run_id].clear()
        if reason:
            with_retry(self.client.set_tag, run_id, "status_reason", reason[:PARAM_VALUE_LIMIT])
        with_retry(self.client.set_terminated, run_id, status)

    def run_url(self, agent: int) -> str:
        run_id = self.runs[agent]
        if self.tracking_uri.startswith("http"):
            return f"{self.tracking_uri.rstrip('/')}/#/experiments/{self.experiment_id}/runs/{run_id}"
        return f"run {run_id} (experiment {self.experiment_id})"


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

    def flush(self) -> None:
        pass

    def set_tags(self, agent, tags) -> None:
        pass

    def log_artifact(self, agent, path, artifact_path=None) -> None:
        pass

    def end_run(self, agent, status="FINISHED", reason=None) -> None:
        pass
