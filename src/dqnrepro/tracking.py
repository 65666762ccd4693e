"""MLflow tracking: one run per agent, metrics buffered and written in batches.

The default store is MLflow 3's own default, a SQLite database ``mlflow.db`` in the folder the
command runs from, given as an absolute URI so a plain ``mlflow ui`` there shows it.
``MLFLOW_TRACKING_URI`` wins over the config's ``tracking_uri``.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import json
import logging
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, Protocol, TypeVar

from dqnrepro.errors import ConfigError
from dqnrepro.files import atomic_write_text, loads_json, read_user_text
from dqnrepro.lease import HEARTBEAT_S, SETTLE_S, LeaseLost, Owner, lease_tag, leases_of, winner
from dqnrepro.policy_model import MODEL_NAME, MODEL_NAMES, log_policy_model
from dqnrepro.uris import (
    MLFLOW_TABLES,
    check_sqlite_owner,
    check_store_scheme,
    credentials_removed,
    parse_store,
    runs_view,
    tag_filter,
    without_credentials,
)

PARAM_VALUE_LIMIT = 6000  # MLflow's cap; longer values would be cut silently
TRUNCATION_MARKER = "...[truncated]"
METRICS_PER_BATCH = 1000  # log_batch limits
PARAMS_PER_BATCH = 100
T = TypeVar("T")

if TYPE_CHECKING:  # MLflow is imported where it is used: a job's own process may never need it
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient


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


def local_artifact_root(tracking_uri: str) -> str | None:
    """Artifacts of a local SQLite store go to ``mlartifacts/`` beside the database (not ``./mlruns``)."""
    db = sqlite_path(tracking_uri)
    return str(db.parent / "mlartifacts") if db is not None else None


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


def machine_state() -> dict[str, str]:
    """Where a run trained (tags cpu_model, cpu_cores: the cores this process may use): timings from two
    machines are never compared unlabelled."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 0
    return {"cpu_model": model, "cpu_cores": str(cores)}


def git_state() -> dict[str, str]:
    """The source's commit and whether it had uncommitted changes (tags git_commit, git_dirty)."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if head.returncode != 0:
            return {"git_commit": "unknown"}
        # the ledger and the pages made from it are data a study appends to while it runs, not code
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ":(top)"]
            + [":(top,exclude)results", ":(top,exclude)docs"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return {"git_commit": head.stdout.strip(), "git_dirty": str(bool(status.stdout.strip())).lower()}
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": "unknown"}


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


def _chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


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


# --- writes other than metrics, kept in order while a server is away and saved to unsent.json
@dataclass(frozen=True)
class TagsWrite:
    run_id: str
    tags: dict[str, str]


@dataclass(frozen=True)
class ArtifactWrite:
    run_id: str
    local_path: str
    artifact_path: str | None


@dataclass(frozen=True)
class ModelWrite:
    """The agent's policy file as the run's MLflow model (``policy_model.log_policy_model``)."""

    run_id: str
    local_path: str
    step: int
    name: str = MODEL_NAME


@dataclass(frozen=True)
class RunEnd:
    run_id: str
    status: str
    reason: str | None


@dataclass(frozen=True)
class EndJobRuns:
    """End every RUNNING run of ``experiment_id`` whose ``resume_checkpoint`` tag is this job's: the runs
    a server created while the job never heard back (it went away mid-request), whose ids the job lacks."""

    experiment_id: str
    resume_checkpoint: str
    status: str
    reason: str


Write = TagsWrite | ArtifactWrite | ModelWrite | RunEnd | EndJobRuns


def send(client: MlflowClient, write: Write, patience_s: float = LOCKED_WAIT_S) -> None:
    """Perform one deferred write now (raises what the store raises)."""
    from mlflow.entities import RunTag

    match write:
        case TagsWrite(run_id, tags):
            with_retry(
                client.log_batch, run_id, patience_s=patience_s, tags=[RunTag(k, v) for k, v in tags.items()]
            )
        case ArtifactWrite(run_id, local_path, artifact_path):
            client.log_artifact(run_id, local_path, artifact_path)
        case ModelWrite(run_id, local_path, step, name):
            log_policy_model(client, run_id, local_path, step, name)
        case RunEnd(run_id, status, reason):
            if reason:
                with_retry(
                    client.set_tag, run_id, "status_reason", reason[:PARAM_VALUE_LIMIT], patience_s=patience_s
                )
            with_retry(client.set_terminated, run_id, status, patience_s=patience_s)
        case EndJobRuns(experiment_id, checkpoint, status, reason):
            for run in job_runs_still_running(client, experiment_id, checkpoint):
                send(client, RunEnd(run.info.run_id, status, reason), patience_s)
        case _:
            raise TypeError(f"no way to send a {type(write).__name__}")


def job_runs_still_running(client: MlflowClient, experiment_id: str, resume_checkpoint: str) -> list:
    """The RUNNING runs tagged as the job's whose checkpoint is ``resume_checkpoint``."""
    found = client.search_runs(
        [experiment_id],
        f"{tag_filter('resume_checkpoint', resume_checkpoint)} and attributes.status = 'RUNNING'",
    )
    return [run for run in found if run.data.tags.get("resume_checkpoint") == resume_checkpoint]


def unsent_entry(record: dict[str, Any], write: Write) -> None:
    """Add a write to unsent.json's record (``runs``: per run; ``end_job_runs``: the job's unlisted runs);
    every kind of write has its place (or it is an error)."""
    runs = record.setdefault("runs", {})
    match write:
        case TagsWrite(run_id, tags):
            runs.setdefault(run_id, {}).setdefault("tags", {}).update(tags)
        case ArtifactWrite(run_id, local_path, artifact_path):
            runs.setdefault(run_id, {}).setdefault("artifacts", []).append([local_path, artifact_path])
        case ModelWrite(run_id, local_path, step, name):
            runs.setdefault(run_id, {}).setdefault("models", []).append([local_path, step, name])
        case RunEnd(run_id, status, reason):
            run = runs.setdefault(run_id, {})
            if reason:
                run.setdefault("tags", {})["status_reason"] = reason[:PARAM_VALUE_LIMIT]
            run["status"] = status
        case EndJobRuns(experiment_id, checkpoint, status, reason):
            record.setdefault("end_job_runs", []).append([experiment_id, checkpoint, status, reason])
        case _:
            raise TypeError(f"unsent.json has no place for a {type(write).__name__}")


def flush_or_save(
    flush: Callable[[], bool],
    save_unsent: Callable[[], Path],
    give_up_after_s: float,
    give_up: Callable[[], bool] | None,
) -> Path | None:
    """A tracker's ``close``: flush until everything went, or until ``give_up_after_s`` seconds passed
    or ``give_up()`` says so; then save what is left and return the file (None if nothing was left)."""
    deadline = time.monotonic() + give_up_after_s
    while not flush():
        if time.monotonic() > deadline or (give_up is not None and give_up()):
            return save_unsent()
        time.sleep(min(2.0, give_up_after_s / 10 or 0.1))
    return None


class RunTracker(Protocol):
    """What the loop asks of tracking; ``Tracker`` (MLflow) and ``NullTracker`` (nothing) provide it.
    Runs are keyed by the agent's seed."""

    tracking_uri: str
    experiment_id: str
    runs: dict[int, str]

    def start_runs(
        self, seeds: list[int], run_names: list[str], tags: list[dict[str, str]], params: dict[str, str]
    ) -> dict[int, str]: ...

    def attach(
        self, run_ids: Mapping[int, str], reopen: list[int], study: str | None = None, queued: bool = False
    ) -> dict[int, dict[str, float]]: ...

    def log_metrics(self, seed: int, metrics: Mapping[str, float], step: int) -> None: ...

    def set_tags(self, seed: int, tags: Mapping[str, str]) -> None: ...

    def log_artifact(self, seed: int, path: Path, artifact_path: str | None = None) -> None: ...

    def log_model(self, seed: int, policy_file: Path, step: int, name: str = MODEL_NAME) -> None: ...

    def end_run(self, seed: int, status: str = "FINISHED", reason: str | None = None) -> None: ...

    def maybe_flush(self) -> None: ...

    def flush(self) -> bool: ...

    def close(self, unsent_path: Path, give_up: Callable[[], bool] | None = None) -> Path | None: ...


# MLflow 3's UI opens an experiment by its kind: without one it guesses, and shows its GenAI view (traces)
# to an experiment of training runs; "custom_model_development" opens the runs table ("Model training").
EXPERIMENT_KIND = "mlflow.experimentKind"
TRAINING_KIND = "custom_model_development"


class Tracker:
    """Runs of one population: ``runs[seed]`` is that agent's MLflow run id.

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
        locked_wait_s: float = LOCKED_WAIT_S,
        owner: Owner | None = None,
    ) -> None:
        self.tracking_uri = without_credentials(tracking_uri)  # what messages, results and tags show
        self.owner = owner or Owner.this_process()  # the job its runs' leases name (dqnrepro.lease)
        if tracking_uri.startswith("http"):
            # MLflow's own retries would block the loop for minutes per call during an outage;
            # the tracker retries at every flush instead.
            os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
            os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
        self.locked_wait_s = locked_wait_s
        quiet_locked_store_errors()
        check_local_store(tracking_uri)
        check_mlflow_schema(tracking_uri)  # before the creation lock: nothing lands beside another's file
        from mlflow.tracking import MlflowClient

        try:
            with store_creation_lock(tracking_uri):  # the first use builds a fresh store's schema
                self.client = MlflowClient(tracking_uri=tracking_uri)
                self.experiment_id = self._call(self._get_or_create_experiment, experiment_name)
        except ConfigError:
            raise
        except Exception as err:
            raise store_error(self.tracking_uri, err, "opening the store") from None
        self.flush_every_s = flush_every_s
        self.give_up_after_s = give_up_after_s
        self.runs: dict[int, str] = {}
        self._pending: dict[str, list[Metric]] = {}
        self._deferred: list[Write] = []  # tags, artifacts, run ends, in order
        self._floor: dict[tuple[str, str], int] = {}  # (run, key) -> last step already stored (resume)
        self.outage_since: float | None = None
        self._away = "the store did not answer"  # why, once an outage starts (store_away)
        self._last_flush = time.monotonic()
        self._held: list[str] = []  # the runs this job holds the lease of
        self._claimed = self._heartbeat = time.time()
        self._lease_checked = 0.0  # (monotonic) when the leases were last read back
        self._lost: str | None = None  # why this job no longer owns its runs: nothing more is written

    def _call(self, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        return with_retry(fn, *args, patience_s=self.locked_wait_s, **kwargs)

    def _get_or_create_experiment(self, name: str) -> str:
        from mlflow.exceptions import MlflowException

        found = self.client.get_experiment_by_name(name)
        if found is not None:
            if found.tags.get(EXPERIMENT_KIND) is None:  # one made before the kind was set
                self.client.set_experiment_tag(found.experiment_id, EXPERIMENT_KIND, TRAINING_KIND)
            return found.experiment_id
        try:
            return self.client.create_experiment(
                name,
                artifact_location=local_artifact_root(self.tracking_uri),
                tags={EXPERIMENT_KIND: TRAINING_KIND},
            )
        except MlflowException:  # created meanwhile by a parallel job
            found = self.client.get_experiment_by_name(name)
            if found is None:
                raise
            return found.experiment_id

    def start_runs(
        self, seeds: list[int], run_names: list[str], tags: list[dict[str, str]], params: dict[str, str]
    ) -> dict[int, str]:
        """One run per agent. If the store fails part-way, the runs already created are ended FAILED
        (now, or through ``close``'s unsent.json) and the error says what kind of failure it was."""
        from mlflow.entities import Param

        param_list = [Param(k, v) for k, v in params.items()]
        lease = dict([lease_tag(self.owner, self._claimed, self._heartbeat)])  # a new run: no other holder
        try:
            for seed, name, run_tags in zip(seeds, run_names, tags, strict=True):
                run_tags = {**run_tags, **lease}
                run = self._call(self.client.create_run, self.experiment_id, run_name=name, tags=run_tags)
                self.runs[seed] = run.info.run_id
                self._held.append(run.info.run_id)
                self._pending[run.info.run_id] = []
                for chunk in _chunks(param_list, PARAMS_PER_BATCH):
                    self._call(self.client.log_batch, run.info.run_id, params=chunk)
        except Exception as err:
            reason = f"the store failed while the job's runs were being started ({_first_line(str(err))})"
            self._deferred += [RunEnd(run_id, "FAILED", reason) for run_id in self.runs.values()]
            checkpoint = tags[0].get("resume_checkpoint") if tags else None
            if checkpoint:  # a run the server made while its answer was lost: found by its tag
                self._deferred.append(EndJobRuns(self.experiment_id, checkpoint, "FAILED", reason))
            self.outage_since = self.outage_since or time.monotonic()
            doing = f"starting run {len(self.runs) + 1} of {len(seeds)}"
            raise store_error(self.tracking_uri, err, doing) from None
        return self.runs

    def attach(
        self, run_ids: Mapping[int, str], reopen: list[int], study: str | None = None, queued: bool = False
    ) -> dict[int, dict[str, float]]:
        """Continue existing runs (a resumed population): the agents of seeds ``reopen`` go back to
        RUNNING, and for each of their metrics the steps already stored are not logged again. Each run
        must be its agent's (its own tags name ``study`` and the seed): a run id swapped into a
        checkpoint is refused before any run is changed. A run that FINISHED after the checkpoint was
        written stays as it is: returned, seed -> its latest metrics, so that its agent keeps its result
        (all of them FINISHED with no seed still ``queued``: the job is over, refused)."""
        from mlflow.exceptions import MlflowException

        runs = {}
        for seed in reopen:  # every run looked at before any is changed
            run_id = run_ids[seed]
            try:
                runs[seed] = self._call(self.client.get_run, run_id)  # a store another job holds: waited for
            except MlflowException as err:
                raise ConfigError(
                    f"resume: run {run_id} of the checkpoint is not in {self.tracking_uri} "
                    f"({str(err)[:120]}); resume with the tracking_uri the run was logged to"
                ) from None
        for seed, run in runs.items():
            tags = run.data.tags
            if study is not None and (tags.get("study"), tags.get("seed")) != (study, str(seed)):
                raise ConfigError(
                    f"resume: run {run.info.run_id} is not agent {seed} of study {study!r} (its own tags say "
                    f"study {tags.get('study')!r}, seed {tags.get('seed')!r}): a checkpoint reopens only its "
                    "job's own runs; resume that job's own checkpoint.pt"
                )
        finished = {seed: run for seed, run in runs.items() if run.info.status == "FINISHED"}
        if finished and not queued and len(finished) == len(runs):
            ids = ", ".join(r.info.run_id for r in runs.values())
            raise ConfigError(
                f"resume: the runs of this checkpoint's job ({ids}) all FINISHED after it was written: "
                "the job is over, nothing to resume; start afresh"
            )
        self._take_leases([run for seed, run in runs.items() if seed not in finished])
        self.runs = dict(run_ids)
        self._pending = {run_id: [] for run_id in self.runs.values()}
        for seed, run in runs.items():
            if seed in finished:  # it ended after the checkpoint: its result stands, it is not reopened
                continue
            run_id = run.info.run_id
            for key in run.data.metrics:
                steps = [m.step for m in self.client.get_metric_history(run_id, key)]
                if steps:
                    self._floor[(run_id, key)] = max(steps)
            self._call(self.client.update_run, run_id, "RUNNING")
            if "status_reason" in run.data.tags:  # why it stopped no longer holds
                self._call(self.client.delete_tag, run_id, "status_reason")
        return {seed: dict(run.data.metrics) for seed, run in finished.items()}

    def _take_leases(self, runs: list) -> None:
        """This job becomes the one owner of ``runs`` (``dqnrepro.lease``) before any of them changes: refused
        while another job's lease is live; otherwise it writes its own, waits a settle, reads the runs back,
        and keeps them only if its lease wins (the earliest claim, then the smaller job id)."""
        for run in runs:
            holder = winner(leases_of(run.data.tags))
            if holder is not None:
                raise self._held_elsewhere(run.info.run_id, holder)
        self._claimed = self._heartbeat = time.time()
        key, value = lease_tag(self.owner, self._claimed, self._heartbeat)
        started = time.monotonic()
        for run in runs:
            self._call(self.client.set_tag, run.info.run_id, key, value)
        self._held = [run.info.run_id for run in runs]
        time.sleep(max(SETTLE_S, 2 * (time.monotonic() - started) / max(len(runs), 1)))
        for run in runs:
            tags = self._call(self.client.get_run, run.info.run_id).data.tags
            holder = winner(leases_of(tags))
            if holder is None or holder.owner != self.owner:
                self.release_leases()
                raise self._held_elsewhere(run.info.run_id, holder)
            for lease in leases_of(tags):  # an expired lease of a job that is gone: tidied away
                if lease.owner != self.owner and lease.alive() is not None:
                    with contextlib.suppress(Exception):  # gone already (another resume tidied it)
                        self._call(self.client.delete_tag, run.info.run_id, lease_tag(lease.owner, 0, 0)[0])
        self._lease_checked = time.monotonic()

    def _held_elsewhere(self, run_id: str, holder: Any) -> ConfigError:
        who = holder.describe() if holder is not None else "another job"
        return ConfigError(
            f"resume: run {run_id} is being trained by {who}: one job per run, whatever folder or store "
            "spelling it is resumed with; wait for that job to end or stop it (it checkpoints on SIGTERM), "
            "then resume. A lease of a job that is gone expires at once on its own host, and 15 min after "
            "its last heartbeat elsewhere"
        )

    def _check_leases(self) -> None:
        """Before a flush: this job still owns its runs (checked again after an outage, when a job resumed
        on another host may have taken them over), and its leases say it is alive (a heartbeat)."""
        if not self._held or (self.outage_since is None and time.monotonic() - self._lease_checked < 1.0):
            return
        for run_id in self._held:
            holder = winner(leases_of(with_retry(self.client.get_run, run_id, patience_s=0).data.tags))
            if holder is None or holder.owner != self.owner:
                self._lose(run_id, holder)
        self._lease_checked = time.monotonic()
        if time.time() - self._heartbeat >= HEARTBEAT_S:
            self._heartbeat = time.time()
            key, value = lease_tag(self.owner, self._claimed, self._heartbeat)
            for run_id in self._held:
                with_retry(self.client.set_tag, run_id, key, value, patience_s=0)

    def _lose(self, run_id: str, holder: Any) -> NoReturn:
        who = holder.describe() if holder is not None else "another job"
        self._lost = (
            f"run {run_id} was taken over by {who} while this job could not renew its lease; this job "
            "writes nothing more to its runs (the other one logs from its checkpoint) and stops"
        )
        self._pending = {run_id: [] for run_id in self._pending}
        self._deferred = []
        self._held = []
        raise LeaseLost(self._lost)

    def release_leases(self) -> None:
        """The job is done with its runs (ended, or stopped with a checkpoint): its leases are removed, so
        a resume may take them at once anywhere. Best effort: a lease left by an absent store expires."""
        key = lease_tag(self.owner, 0, 0)[0]
        for run_id in self._held:
            with contextlib.suppress(Exception):
                with_retry(self.client.delete_tag, run_id, key, patience_s=0)
        self._held = []

    def log_metrics(self, seed: int, metrics: Mapping[str, float], step: int) -> None:
        self.log_metrics_at(seed, metrics, step, int(time.time() * 1000))

    def log_metrics_at(self, seed: int, metrics: Mapping[str, float], step: int, timestamp_ms: int) -> None:
        """``log_metrics`` with the time the values were logged (ms since the epoch) given."""
        from mlflow.entities import Metric

        if self._lost:
            return
        run_id = self.runs[seed]
        pending = self._pending[run_id]
        if self._floor:  # resumed: what the killed process had already stored is not logged twice
            metrics = {k: v for k, v in metrics.items() if step > self._floor.get((run_id, k), -1)}
        pending.extend(Metric(k, float(v), timestamp_ms, int(step)) for k, v in metrics.items())

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> bool:
        """Send what is pending; True if everything went. During an outage, keep it for the next try."""
        self._last_flush = time.monotonic()
        if self._lost:
            return True  # nothing of this job's is to be written any more
        try:  # no waiting on a store another process holds locked: the next flush tries again
            self._check_leases()
            for run_id, pending in self._pending.items():
                while pending:
                    chunk = pending[:METRICS_PER_BATCH]
                    with_retry(self.client.log_batch, run_id, patience_s=0, metrics=chunk)
                    del pending[: len(chunk)]
            while self._deferred:
                send(self.client, self._deferred[0], patience_s=0)
                self._deferred.pop(0)
        except LeaseLost:
            raise
        except Exception as err:
            if not is_outage(err):
                raise
            if self.outage_since is None:
                self.outage_since = time.monotonic()
                self._away = store_away(self.tracking_uri, err)
                print(
                    f"dqnrepro: {self._away}; training goes on, metrics are kept and retried", file=sys.stderr
                )
            return False
        if self.outage_since is not None:
            back = (
                "the store takes writes again" if sqlite_path(self.tracking_uri) else "tracking server back"
            )
            print(
                f"dqnrepro: {back} after {time.monotonic() - self.outage_since:.0f} s; "
                "the buffered metrics were sent",
                file=sys.stderr,
            )
            self.outage_since = None
        return True

    def _write(self, write: Write) -> None:
        """Perform a write now, or after the pending metrics and writes if any are waiting."""
        if self._lost:
            return
        self._deferred.append(write)
        if self.outage_since is None:
            self.flush()

    def set_tags(self, seed: int, tags: Mapping[str, str]) -> None:
        self._write(TagsWrite(self.runs[seed], {k: str(v) for k, v in tags.items()}))

    def log_artifact(self, seed: int, path: Path, artifact_path: str | None = None) -> None:
        self._write(ArtifactWrite(self.runs[seed], str(path), artifact_path))

    def log_model(self, seed: int, policy_file: Path, step: int, name: str = MODEL_NAME) -> None:
        """A policy file of the agent as its run's MLflow model ``name`` (the dqnrepro flavour)."""
        self._write(ModelWrite(self.runs[seed], str(policy_file), int(step), name))

    def end_run(self, seed: int, status: str = "FINISHED", reason: str | None = None) -> None:
        self._write(RunEnd(self.runs[seed], status, reason))

    def close(self, unsent_path: Path, give_up: Callable[[], bool] | None = None) -> Path | None:
        """Training is over: retry for up to ``give_up_after_s`` seconds (or until ``give_up()`` says so:
        a stop signal leaves no time to wait), then save what is left."""
        unsent = flush_or_save(
            self.flush, lambda: self._save_unsent(unsent_path), self.give_up_after_s, give_up
        )
        if unsent is None:
            self.release_leases()
        return unsent

    def _save_unsent(self, path: Path) -> Path:
        runs = {
            run_id: {"metrics": [[m.key, m.value, m.timestamp, m.step] for m in pending]}
            for run_id, pending in self._pending.items()
        }
        record: dict[str, Any] = {"tracking_uri": self.tracking_uri, "runs": runs}
        for write in self._deferred:
            unsent_entry(record, write)
        atomic_write_text(path, json.dumps(record))
        print(
            f"dqnrepro: the store did not come back within {self.give_up_after_s:.0f} s ({self._away}); "
            f"what it did not get is in {path}, and its runs stay as the store last had them (RUNNING) "
            f"until it is imported:\n  python -m dqnrepro.tracking import {path}",
            file=sys.stderr,
        )
        return path


# What an unsent.json may hold: the writes a job defers (tags its loop sets later, run ends). A run's
# bookkeeping (study, seed, resume_checkpoint, mlflow.*) was written when it started and never comes
# from a file.
IMPORTABLE_TAGS = {"checkpoint", "resumed_at_env_step", "failed_at_env_step", "last_good_checkpoint"}
IMPORTABLE_TAGS |= {"status_reason"}
END_STATUSES = {"FINISHED", "FAILED", "KILLED"}
WRITABLE_STATUSES = ("RUNNING", "KILLED")  # a run its job may still be writing (KILLED: a stopped job's)
RUN_PARTS = {"metrics", "tags", "artifacts", "models", "status"}


UNSENT_MAX_BYTES = 2 * 2**30  # days of a population's metrics held through an outage: far more is not one


def read_unsent(path: Path) -> tuple[str, dict[str, dict], list[EndJobRuns]]:
    """An unsent.json checked whole before anything is sent: (its store, runs, job-wide run ends).
    Every part must be of the kind ``Tracker`` writes; the first that is not is named."""

    def bad(where: str, why: str) -> NoReturn:
        raise ConfigError(
            f"import: {str(path)!r} is not an unsent.json of dqnrepro ({where}: {why}); nothing was imported"
        )

    try:
        record = loads_json(read_user_text(path, "import", UNSENT_MAX_BYTES), f"import: {str(path)!r}")
    except ConfigError as err:
        raise ConfigError(f"{err}; nothing was imported") from None
    except (OSError, ValueError) as err:
        bad("the file", str(err)[:200])
    if not isinstance(record, dict) or not record.keys() <= {"tracking_uri", "runs", "end_job_runs"}:
        bad("the file", "not an object of tracking_uri, runs and end_job_runs")
    uri, runs = record.get("tracking_uri"), record.get("runs")
    if not isinstance(uri, str) or not isinstance(runs, dict):
        bad("the file", "it needs a tracking_uri (text) and runs (an object)")
    for run_id, run in runs.items():
        _check_unsent_run(run_id, run, functools.partial(bad, f"run {run_id!r}"))
    ends = record.get("end_job_runs", [])
    if not isinstance(ends, list) or not all(_is_job_end(e) for e in ends):
        bad("end_job_runs", "each entry is [experiment id, checkpoint, FINISHED/FAILED/KILLED, reason]")
    return uri, runs, [EndJobRuns(*entry) for entry in ends]


def _check_unsent_run(run_id: Any, run: Any, bad: Callable[[str], NoReturn]) -> None:
    def texts(*values: Any) -> bool:
        return all(isinstance(v, str) for v in values)

    if not (isinstance(run_id, str) and len(run_id) == 32 and all(c in "0123456789abcdef" for c in run_id)):
        bad("not an MLflow run id")
    if not isinstance(run, dict) or not run.keys() <= RUN_PARTS:
        bad(f"a run holds only {sorted(RUN_PARTS)}")
    metrics, tags, artifacts = run.get("metrics", []), run.get("tags", {}), run.get("artifacts", [])
    if not isinstance(metrics, list) or not all(_is_metric(m) for m in metrics):
        bad("each metric is [key, number, timestamp, step]")
    if not isinstance(tags, dict) or not all(texts(k, v) for k, v in tags.items()):
        bad("tags are text")
    if not tags.keys() <= IMPORTABLE_TAGS:
        bad(f"tags {sorted(set(tags) - IMPORTABLE_TAGS)} are a run's bookkeeping, never imported")
    if not isinstance(artifacts, list) or not all(
        isinstance(a, list) and len(a) == 2 and texts(a[0]) and (a[1] is None or texts(a[1]))
        for a in artifacts
    ):
        bad("each artifact is [local file, artifact folder or null]")
    models = run.get("models", [])
    if not isinstance(models, list) or not all(
        isinstance(m, list)
        and len(m) == 3
        and texts(m[0], m[2])
        and type(m[1]) is int
        and m[2] in MODEL_NAMES
        for m in models
    ):
        bad(f"each model is [local policy file, env step, one of {list(MODEL_NAMES)}]")
    if "status" in run and run["status"] not in END_STATUSES:
        bad(f"status {run['status']!r} is not one of {sorted(END_STATUSES)}")


def _is_metric(entry: Any) -> bool:
    numbers = (int, float)
    return (
        isinstance(entry, list)
        and len(entry) == 4
        and isinstance(entry[0], str)
        and 0 < len(entry[0]) <= 250
        and isinstance(entry[1], numbers)
        and not isinstance(entry[1], bool)
        and all(isinstance(v, int) and not isinstance(v, bool) for v in entry[2:])
    )


def _is_job_end(entry: Any) -> bool:
    return (
        isinstance(entry, list)
        and len(entry) == 4
        and all(isinstance(v, str) for v in entry)
        and entry[2] in END_STATUSES
    )


IMPORT_STORE_MISSING = (
    "import: the store {shown!r} does not exist (an import never creates one); give the store the job "
    "logged to with --tracking-uri; nothing was imported"
)


def check_import_store(uri: str) -> None:
    """An import writes into a store that exists, never creates one (``check_existing_store``)."""
    check_existing_store(uri, IMPORT_STORE_MISSING)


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


def import_unsent(path: Path, tracking_uri: str | None = None) -> int:
    """Send a file written by ``Tracker`` during an outage to the tracking server; returns points sent.

    The file may have come from anywhere, so it is checked whole first (``read_unsent``) and nothing is
    sent unless every part of it is the job's own: each run must be one its job created (its
    ``resume_checkpoint`` tag names a file in the folder that holds ``path``) and still RUNNING or KILLED,
    artifacts must lie in that folder, and only the tags a job defers may be set. What will change is
    printed first. Each run's part leaves the file once it is sent, so an import cut short goes on where
    it stopped when it is run again; a file sent whole is renamed ``unsent.json.imported``.
    """
    from mlflow.tracking import MlflowClient

    path = Path(path).resolve()
    uri, runs, job_ends = read_unsent(path)
    given = (tracking_uri, "--tracking-uri") if tracking_uri else (uri, f"the store of {path}")
    uri = parse_store(*given).uri
    check_import_store(uri)
    client = MlflowClient(tracking_uri=uri)
    shown = without_credentials(uri)
    try:
        plan = [_import_plan(client, path.parent, run_id, run) for run_id, run in runs.items()]
        for end in job_ends:
            if Path(end.resume_checkpoint).resolve().parent != path.parent:
                raise ConfigError(
                    f"import: end_job_runs names {end.resume_checkpoint!r}, not a checkpoint of the job of "
                    f"{path.parent}; nothing was imported"
                )
            unlisted = job_runs_still_running(client, end.experiment_id, end.resume_checkpoint)
            plan += [
                f"run {r.info.run_id} ({r.info.run_name}): status RUNNING -> {end.status}" for r in unlisted
            ]
    except ConfigError:
        raise
    except Exception as err:
        raise store_error(shown, err, "reading the runs to import") from None
    for line in plan:
        print(f"import: {line}")
    return _send_unsent(client, path, uri, runs, job_ends)


def _send_unsent(client: MlflowClient, path: Path, uri: str, runs: dict, job_ends: list[EndJobRuns]) -> int:
    """Send the checked runs one by one; a run sent leaves the file (an import cut short resumes)."""
    from mlflow.entities import Metric, RunTag

    sent = 0
    left = dict(runs)
    try:
        for run_id, run in runs.items():
            metrics = [Metric(k, float(v), int(t), int(s)) for k, v, t, s in run.get("metrics", [])]
            for chunk in _chunks(metrics, METRICS_PER_BATCH):
                with_retry(client.log_batch, run_id, metrics=chunk)
                sent += len(chunk)
            if run.get("tags"):
                with_retry(client.log_batch, run_id, tags=[RunTag(k, v) for k, v in run["tags"].items()])
            for local, artifact_path in run.get("artifacts", []):
                client.log_artifact(run_id, local, artifact_path)
            for local, step, name in run.get("models", []):
                log_policy_model(client, run_id, local, step, name)
            if run.get("status"):
                with_retry(client.set_terminated, run_id, run["status"])
            del left[run_id]
            _rewrite_unsent(path, uri, left, job_ends)
        for end in job_ends:
            send(client, end)
    except Exception as err:
        problem = store_error(without_credentials(uri), err, f"importing run {next(iter(left), '-')}")
        raise ConfigError(
            f"{problem}; the runs sent so far left {path}: import it again to send the rest"
        ) from None
    if not left:  # kept, under a name that says it went (importing it twice would double its points)
        path.replace(path.with_name(path.name + ".imported"))
    return sent


def _rewrite_unsent(path: Path, uri: str, runs: dict, job_ends: list[EndJobRuns]) -> None:
    ends = [[e.experiment_id, e.resume_checkpoint, e.status, e.reason] for e in job_ends]
    atomic_write_text(path, json.dumps({"tracking_uri": uri, "runs": runs, "end_job_runs": ends}))


def _import_plan(client: MlflowClient, folder: Path, run_id: str, run: dict) -> str:
    """Check that one run's part of an unsent.json is its job's own; say what it will change."""

    def refuse(why: str) -> NoReturn:
        raise ConfigError(f"import: run {run_id}: {why}; nothing was imported")

    from mlflow.exceptions import MlflowException

    try:
        stored = client.get_run(run_id)
    except MlflowException as err:
        if is_outage(err):  # the store did not answer: said as such by the caller
            raise
        refuse(f"not in the store ({str(err)[:120]})")
    checkpoint = stored.data.tags.get("resume_checkpoint")
    if checkpoint is None or Path(checkpoint).resolve().parent != folder:
        refuse(f"it was not started by the job of {folder} (its resume_checkpoint tag: {checkpoint!r})")
    if stored.info.status not in WRITABLE_STATUSES:
        refuse(f"it is {stored.info.status} in the store; an import writes only into RUNNING or KILLED runs")
    holder = winner(leases_of(stored.data.tags))  # the file's own job has ended: a live lease is another's
    if holder is not None:
        refuse(f"it is being trained by {holder.describe()} (resumed meanwhile); import once it has ended")
    for local, *_ in run.get("artifacts", []) + run.get("models", []):
        if not Path(local).resolve().is_relative_to(folder) or not Path(local).is_file():
            refuse(f"artifact {local!r} is not a file in the job's folder {folder}")
    status = run.get("status")
    changes = [f"{len(run.get('metrics', []))} metric points", f"{len(run.get('tags', {}))} tags"]
    changes.append(f"{len(run.get('artifacts', []))} artifacts")
    if run.get("models"):
        changes.append(f"{len(run['models'])} policy models")
    if status:
        changes.append(f"status {stored.info.status} -> {status}")
    return f"run {run_id} ({stored.info.run_name}): " + ", ".join(changes)


class NullTracker:
    """The tracker's interface with nothing written (``logging.mlflow=false``): what tracking costs is
    measured against this."""

    tracking_uri = "none (logging.mlflow=false)"
    experiment_id = ""

    def __init__(self) -> None:
        self.runs: dict[int, str] = {}

    def start_runs(
        self, seeds: list[int], run_names: list[str], tags: list[dict[str, str]], params: dict[str, str]
    ) -> dict[int, str]:
        # added to: a refilling population starts a queued seed's run when it takes a row
        self.runs.update({seed: f"offline-{len(self.runs) + k}" for k, seed in enumerate(seeds)})
        return self.runs

    def attach(
        self, run_ids: Mapping[int, str], reopen: list[int], study: str | None = None, queued: bool = False
    ) -> dict[int, dict[str, float]]:
        self.runs = dict(run_ids)
        return {}  # no store to say which runs finished

    def log_metrics(self, seed: int, metrics: Mapping[str, float], step: int) -> None:
        pass

    def set_tags(self, seed: int, tags: Mapping[str, str]) -> None:
        pass

    def log_artifact(self, seed: int, path: Path, artifact_path: str | None = None) -> None:
        pass

    def log_model(self, seed: int, policy_file: Path, step: int, name: str = MODEL_NAME) -> None:
        pass

    def end_run(self, seed: int, status: str = "FINISHED", reason: str | None = None) -> None:
        pass

    def maybe_flush(self) -> None:
        pass

    def flush(self) -> bool:
        return True

    def close(self, unsent_path: Path, give_up: Callable[[], bool] | None = None) -> Path | None:
        return None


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


if __name__ == "__main__":
    from dqnrepro.uris import credentials_to_environment  # a store's password off the command line

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)
    main()
