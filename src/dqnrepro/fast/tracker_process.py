"""A fast path (``dqnrepro.fast``; plain path: the ``Tracker`` in the job's own process, which
``fast_paths=false`` or ``logging.mlflow_process=inline`` chooses). MLflow in a process of its own: the
job's ``Tracker`` runs there, and the job talks to it through a pipe.

Why: importing MLflow and its SQLAlchemy store takes longer than importing torch (docs/performance.md),
and a job needs neither until its runs start. A command-line job starts this process first thing, so
MLflow's import runs on another core while the job imports torch, validates its config and builds its
components; the job never imports MLflow itself.

What stays the same: the ``Tracker`` in the other process is the one a job would otherwise hold (its
batching, outage retries and unsent.json), and its errors are raised in the job. Opening the store,
starting and reopening runs and ``flush`` wait for the answer; tags, artifacts, run ends and the
loop's periodic ``maybe_flush`` are sent without waiting (an error of theirs is raised by the next
call that waits; ``close`` always waits), and ``log_metrics`` is kept in the job and sent with the
next request, in order, with the time it was logged. The process does nothing until the job asks (no
store is opened before the config has been validated), ignores Ctrl-C and SIGTERM (the job handles
them and still writes its runs' ends through it), and exits once the job's end of the pipe closes and
every request sent has been carried out, whichever way the job ends.

    TrackerProcess                 (the job)   --(pickled requests)-->   serve()   (MLflow's process)
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import os
import pickle
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

_worker: _Worker | None = None  # this process's MLflow process, shared by its jobs one after another


class TrackerProcessError(RuntimeError):
    """The MLflow process stopped answering (it died, or its pipe broke)."""


class _Worker:
    """The child process and its two pipe ends; requests are numbered so that a reply a stop signal
    interrupted the reading of is never taken for the next request's."""

    def __init__(self) -> None:
        package_root = str(Path(__file__).resolve().parents[2])  # the same dqnrepro as this process's
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [package_root, os.environ.get("PYTHONPATH")])),
        }
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from dqnrepro.fast.tracker_process import serve; serve()"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.requests: IO[bytes] = self.proc.stdin
        self.replies: IO[bytes] = self.proc.stdout
        self.sequence = 0
        self.used = False

    def cast(self, request: tuple) -> None:
        """A request whose answer is not waited for; if it fails, the next ``call`` raises its error."""
        self.used = True
        try:
            pickle.dump((0, request), self.requests)
            self.requests.flush()
        except OSError as err:
            raise self._stopped(err) from None

    def call(self, request: tuple) -> Any:
        """A request and its answer (or its error, or that of a request cast before it)."""
        self.used = True
        self.sequence += 1
        number = self.sequence
        try:
            pickle.dump((number, request), self.requests)
            self.requests.flush()
            while True:
                answer, kind, value = pickle.load(self.replies)
                if answer == number:
                    break
        except (OSError, EOFError, pickle.UnpicklingError) as err:
            raise self._stopped(err) from None
        if kind == "error":
            raise value
        return value

    def _stopped(self, err: BaseException) -> TrackerProcessError:
        return TrackerProcessError(
            f"the MLflow process (pid {self.proc.pid}) stopped answering ({type(err).__name__}: {err}); "
            "what it had not yet written is lost"
        )

    def release(self) -> None:
        """Close the pipe: the process carries out what is left in it and exits; one never used is
        killed (it holds nothing)."""
        if not self.used:
            self.proc.kill()
        with contextlib.suppress(OSError):
            self.requests.close()

    def stop(self, wait_s: float = 30.0) -> None:
        """``release``, then wait for the process to end."""
        self.release()
        try:
            self.proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.replies.close()


def prestart() -> None:
    """Start this process's MLflow process now, so that its imports overlap the job's own."""
    global _worker
    if _worker is None or _worker.proc.poll() is not None:
        _worker = _Worker()
        atexit.register(_at_exit)


def discard() -> None:
    """A job without MLflow: stop a process started for nothing."""
    global _worker
    if _worker is not None:
        _worker.stop()
        _worker = None


def _at_exit() -> None:
    """This process ends: closing the pipe lets the MLflow process carry out what is left in it and exit
    (not waited for: a job's last call, ``close``, waited for everything before it); one never used is
    killed."""
    if _worker is not None:
        _worker.release()


def cpu_seconds() -> float:
    """CPU seconds (user and system) the MLflow process has used so far; 0 without one, or where the
    system does not say (read from Linux's /proc: no dependency for one number)."""
    if _worker is None:
        return 0.0
    try:
        fields = Path(f"/proc/{_worker.proc.pid}/stat").read_text().rpartition(")")[2].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def should_use(setting: str, fast_paths: bool = True) -> bool:
    """``logging.mlflow_process``: ``auto`` uses the process unless the fast paths are off or this one
    has imported MLflow already (a test session, a sweep's launcher: the import is paid, and the process
    would pay it again); ``separate`` always, ``inline`` never."""
    return setting == "separate" or (setting == "auto" and fast_paths and "mlflow" not in sys.modules)


class TrackerProcess:
    """``RunTracker`` for a job, backed by a ``Tracker`` in the MLflow process (the constructor takes
    ``Tracker``'s arguments and raises what it raises)."""

    def __init__(
        self,
        tracking_uri: str,
        experiment_name: str,
        flush_every_s: float = 10.0,
        give_up_after_s: float = 60.0,
        locked_wait_s: float = 60.0,
    ) -> None:
        from dqnrepro.lease import Owner

        prestart()
        assert _worker is not None
        self._worker = _worker
        self.tracking_uri = tracking_uri
        self.flush_every_s = flush_every_s
        self.give_up_after_s = give_up_after_s
        self.runs: dict[int, str] = {}
        self._metrics: list[tuple[int, dict[str, float], int, int]] = []  # logged, not yet sent
        self._last_flush = time.monotonic()
        owner = Owner.this_process()  # the job's process, which its runs' leases name, not MLflow's
        args = (tracking_uri, experiment_name, flush_every_s, give_up_after_s, locked_wait_s, owner)
        self._id, self.experiment_id = self._worker.call(("open", args))

    def _call(self, method: str, *args: Any) -> Any:
        metrics, self._metrics = self._metrics, []
        result, self.runs = self._worker.call(("call", self._id, metrics, method, args))
        return result

    def _cast(self, method: str, *args: Any) -> None:
        """Tags, artifacts and run ends: written by the MLflow process while this one goes on (in order;
        an artifact's file is final when it is logged)."""
        metrics, self._metrics = self._metrics, []
        self._worker.cast(("cast", self._id, metrics, method, args))

    def start_runs(
        self, seeds: list[int], run_names: list[str], tags: list[dict[str, str]], params: dict[str, str]
    ) -> dict[int, str]:
        return dict(self._call("start_runs", seeds, run_names, tags, params))

    def attach(
        self, run_ids: Mapping[int, str], reopen: list[int], study: str | None = None, queued: bool = False
    ) -> dict[int, dict[str, float]]:
        return dict(self._call("attach", dict(run_ids), list(reopen), study, queued))

    def log_metrics(self, seed: int, metrics: Mapping[str, float], step: int) -> None:
        self._metrics.append((seed, dict(metrics), step, int(time.time() * 1000)))

    def set_tags(self, seed: int, tags: Mapping[str, str]) -> None:
        self._cast("set_tags", seed, dict(tags))

    def log_artifact(self, seed: int, path: Path, artifact_path: str | None = None) -> None:
        self._cast("log_artifact", seed, path, artifact_path)

    def log_model(self, seed: int, policy_file: Path, step: int, name: str = "policy") -> None:
        self._cast("log_model", seed, policy_file, step, name)

    def end_run(self, seed: int, status: str = "FINISHED", reason: str | None = None) -> None:
        self._cast("end_run", seed, status, reason)

    def maybe_flush(self) -> None:
        """The loop's periodic flush: sent without waiting, so the store's writes happen while the
        agents train (``flush``, which checkpoints and the end call, waits)."""
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self._last_flush = time.monotonic()
            self._cast("flush")

    def flush(self) -> bool:
        self._last_flush = time.monotonic()
        return bool(self._call("flush"))

    def close(self, unsent_path: Path, give_up: Callable[[], bool] | None = None) -> Path | None:
        """``Tracker.close`` with its waiting done here, where ``give_up`` (a stop signal's flag) lives."""
        from dqnrepro.tracking.writes import flush_or_save  # (not at the top: prestart runs before anything)

        unsent = flush_or_save(
            self.flush, lambda: self._call("_save_unsent", unsent_path), self.give_up_after_s, give_up
        )
        if unsent is None:
            self._call("release_leases")
        return unsent


def _reply(out: IO[bytes], number: int, kind: str, value: Any) -> None:
    try:
        data = pickle.dumps((number, kind, value))
        if kind == "error":
            pickle.loads(data)  # an exception pickles, yet some cannot be rebuilt from what they pickled
    except Exception:  # an error whose type does not pickle: its type and text still reach the job
        data = pickle.dumps((number, "error", RuntimeError(f"{type(value).__name__}: {value}")))
    out.write(data)
    out.flush()


def serve() -> None:
    """The MLflow process's loop: answer the job's requests until its end of the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the job handles a stop and still writes through us
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    requests = sys.stdin.buffer
    replies = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # anything printed goes to stderr, not into the pipe
    import mlflow.store.tracking.sqlalchemy_store  # noqa: F401  (the default store's import, paid now)
    import mlflow.tracking  # noqa: F401

    from dqnrepro.tracking import Tracker

    trackers: dict[int, Tracker] = {}
    failed: Exception | None = None  # the error of a cast request, raised at the next call
    while True:
        try:
            number, request = pickle.load(requests)
        except EOFError:  # the job is gone; whoever waits for this process's output waits for its exit,
            gc.freeze()  # which would otherwise walk MLflow's objects once more
            return
        try:
            if request[0] == "open":
                tracker = Tracker(*request[1])
                trackers[len(trackers)] = tracker
                _reply(replies, number, "ok", (len(trackers) - 1, tracker.experiment_id))
                continue
            kind, tracker_id, metrics, method, args = request
            if kind == "call" and failed is not None:
                earlier, failed = failed, None
                raise earlier
            tracker = trackers[tracker_id]
            for seed, values, step, timestamp_ms in metrics:
                tracker.log_metrics_at(seed, values, step, timestamp_ms)
            result = getattr(tracker, method)(*args)
            if kind == "call":
                _reply(replies, number, "ok", (result, dict(tracker.runs)))
        except Exception as err:
            if request[0] == "cast":
                failed = failed or err
            else:
                _reply(replies, number, "error", err)
