"""The tracker the loop writes through: one MLflow run per agent, keyed by its seed, metrics buffered and
written in batches, a store's outage waited out while training goes on.

    RunTracker                  what the loop asks of tracking (start_runs, attach, log_metrics, set_tags,
                                log_artifact, log_model, end_run, maybe_flush, flush, close)
    Tracker(uri, experiment)    MLflow: batched writes held through an outage, one job's lease on its runs,
                                what never went saved to unsent.json
    NullTracker                 nothing written (logging.mlflow=false): what tracking costs is measured
                                against it
    EXPERIMENT_KIND, TRAINING_KIND  the experiment tag that makes MLflow's UI open the runs table

The lease methods (``_take_leases``, ``_check_leases``, ``release_leases``) stay in ``Tracker``: they
read and change the same state as its writes (the runs it holds, what is pending, the outage), and a
lost lease empties what is pending; ``dqnrepro.lease`` holds the lease itself (its tag, its expiry,
the tie-break).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, Protocol, TypeVar

from dqnrepro.errors import ConfigError
from dqnrepro.files import atomic_write_text
from dqnrepro.lease import HEARTBEAT_S, SETTLE_S, LeaseLost, Owner, lease_tag, leases_of, winner
from dqnrepro.policy_model import MODEL_NAME
from dqnrepro.tracking.opening import check_local_store, check_mlflow_schema, store_creation_lock
from dqnrepro.tracking.outage import (
    LOCKED_WAIT_S,
    _first_line,
    is_outage,
    quiet_locked_store_errors,
    store_away,
    store_error,
    with_retry,
)
from dqnrepro.tracking.store import local_artifact_root, sqlite_path
from dqnrepro.tracking.writes import (
    METRICS_PER_BATCH,
    PARAMS_PER_BATCH,
    ArtifactWrite,
    EndJobRuns,
    ModelWrite,
    RunEnd,
    TagsWrite,
    Write,
    _chunks,
    flush_or_save,
    send,
    unsent_entry,
)
from dqnrepro.uris import without_credentials

T = TypeVar("T")

if TYPE_CHECKING:  # MLflow is imported where it is used: a job's own process may never need it
    from mlflow.entities import Metric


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
