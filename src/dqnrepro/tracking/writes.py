"""What a run is sent, in MLflow's shapes and within its limits: the parameters flattened, and the writes
other than metrics (tags, artifacts, models, run ends) as typed values, kept in order while a store is
away, sent when it is back or saved to ``unsent.json``.

    flatten(config)                       a nested config as {"agent.gamma": "0.99", ...}, cut to MLflow's cap
    PARAM_VALUE_LIMIT, TRUNCATION_MARKER  MLflow's cap on a value; the marker a value cut to it ends with
    METRICS_PER_BATCH, PARAMS_PER_BATCH   log_batch's limits
    TagsWrite, ArtifactWrite, ModelWrite, RunEnd, EndJobRuns  the deferred writes (``Write``: any of them)
    send(client, write, patience_s)       perform one deferred write now
    job_runs_still_running(client, experiment_id, checkpoint)  a job's RUNNING runs, found by their tag
    unsent_entry(record, write)           a write's place in unsent.json's record
    flush_or_save(flush, save_unsent, give_up_after_s, give_up)  a tracker's close: flush until all went,
                                          else save what is left

``_chunks`` (a list in batches of a size) is the package's own.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dqnrepro.policy_model import MODEL_NAME, log_policy_model
from dqnrepro.tracking.outage import LOCKED_WAIT_S, with_retry
from dqnrepro.uris import tag_filter

if TYPE_CHECKING:  # MLflow is imported where it is used: a job's own process may never need it
    from mlflow.tracking import MlflowClient


PARAM_VALUE_LIMIT = 6000  # MLflow's cap; longer values would be cut silently
TRUNCATION_MARKER = "...[truncated]"
METRICS_PER_BATCH = 1000  # log_batch limits
PARAMS_PER_BATCH = 100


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


def _chunks(items: list, size: int) -> Iterable[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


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
