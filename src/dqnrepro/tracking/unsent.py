"""``unsent.json``, what a job's tracker could not send before it ended, imported into its store later
(``python -m dqnrepro.tracking import <file>``). The file may have come from anywhere: it is checked
whole, and each run checked to be its job's own, before anything is sent; it is sent run by run, so an
import cut short goes on where it stopped.

    import_unsent(path, tracking_uri)   send a file written by ``Tracker`` during an outage; the points sent
    read_unsent(path)                   the file checked whole: (its store, runs, job-wide run ends)
    check_import_store(uri)             an import writes into a store that exists, never creates one
    IMPORTABLE_TAGS, END_STATUSES, WRITABLE_STATUSES, RUN_PARTS, UNSENT_MAX_BYTES   what a file may hold
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from dqnrepro.errors import ConfigError
from dqnrepro.files import atomic_write_text, loads_json, read_user_text
from dqnrepro.lease import leases_of, winner
from dqnrepro.policy_model import MODEL_NAMES, log_policy_model
from dqnrepro.tracking.opening import check_existing_store
from dqnrepro.tracking.outage import is_outage, store_error, with_retry
from dqnrepro.tracking.writes import METRICS_PER_BATCH, EndJobRuns, _chunks, job_runs_still_running, send
from dqnrepro.uris import parse_store, without_credentials

if TYPE_CHECKING:  # MLflow is imported where it is used
    from mlflow.tracking import MlflowClient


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
