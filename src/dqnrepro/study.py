"""The seed paper's study in one command (``make study``): its algorithm as it ran beside the corrected and
tuned presets, on the same seeds 0-9, under one study name, as training jobs queued on the machine's
cores.

    python -m dqnrepro.study [--study paper10] [--lanes 2] [--logs reports/paper10]

``PAPER10`` lists the jobs, costliest first; ``run_queue`` runs them on ``lanes`` lanes (one per core by
default): each lane takes the next job still waiting as soon as it is free, so no core idles while work
is left, and no two jobs are time-sliced on one core. Each job is a separate ``python -m dqnrepro.train``
process with its own log file; a job that fails does not stop the others, and the study then exits 1
naming it. Ctrl-C or SIGTERM stops every running job (each checkpoints, marks its runs KILLED and logs
the ``resume=...`` that continues it). Every seed trains bit for bit as it would alone, so the layout changes
only the wall time. The report is drawn afterwards by ``analysis.report`` (the Makefile's ``study``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from dqnrepro.config.validation import check_name
from dqnrepro.errors import ConfigError
from dqnrepro.tracking import prepare_store, resolve_tracking_uri


@dataclass(frozen=True)
class StudyJob:
    """One training job of a study: a preset, its first seed and the overrides that size it."""

    experiment: str
    first_seed: int
    overrides: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return f"{self.experiment}-seed{self.first_seed}"

    def command(self, study: str, out: Path) -> list[str]:
        return [
            sys.executable,
            "-m",
            "dqnrepro.train",
            f"+experiment={self.experiment}",
            f"seed={self.first_seed}",
            *self.overrides,
            f"study={study}",
            "logging.progress=false",
            f"hydra.run.dir={out / self.name}",
        ]


# The paper's ten rounds first, as two jobs of five rounds, so both lanes start on the longest work
# (as one job of ten seeds on five rows it held one lane for about twice a five-round job's time while
# the other lane finished the short presets and idled: docs/performance.md); then each short preset as
# two jobs of five seeds, taken by whichever lane comes free.
PAPER10 = (
    StudyJob("cartpole_paper", 0, ("num_seeds=5",)),
    StudyJob("cartpole_paper", 5, ("num_seeds=5",)),
    StudyJob("cartpole_tuned", 0, ("num_seeds=5",)),
    StudyJob("cartpole_tuned", 5, ("num_seeds=5",)),
    StudyJob("cartpole_corrected", 0, ("num_seeds=5",)),
    StudyJob("cartpole_corrected", 5, ("num_seeds=5",)),
)


@dataclass
class Outcome:
    name: str
    returncode: int
    started_s: float  # since the queue began
    wall_s: float
    log: Path


class Queue:
    """Jobs run by ``lanes`` workers in the order given, each taken as soon as a lane is free."""

    def __init__(self, lanes: int, logs: Path, env: dict[str, str] | None = None) -> None:
        if lanes < 1:
            raise ConfigError(f"lanes ({lanes}) must be >= 1")
        self.lanes, self.logs, self.env = lanes, logs, env
        self.running: dict[str, subprocess.Popen] = {}
        self.lock = threading.Lock()
        self.stopping = False
        self.began = time.perf_counter()

    def run(self, jobs: Sequence[tuple[str, list[str]]]) -> list[Outcome]:
        self.logs.mkdir(parents=True, exist_ok=True)
        self.began = time.perf_counter()
        with ThreadPoolExecutor(max_workers=self.lanes, thread_name_prefix="lane") as pool:
            futures = [pool.submit(self._run_one, name, command) for name, command in jobs]
            try:
                return [f.result() for f in futures]
            except BaseException:
                self.stop()
                raise

    def _run_one(self, name: str, command: list[str]) -> Outcome:
        log = self.logs / f"{name}.log"
        started = time.perf_counter() - self.began
        with self.lock:
            if self.stopping:
                return Outcome(name, -signal.SIGTERM, started, 0.0, log)
            print(f"{threading.current_thread().name} at {started:.0f} s: {name}", flush=True)
            with open(log, "w") as out:
                proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=self.env)
            self.running[name] = proc
        returncode = proc.wait()
        with self.lock:
            self.running.pop(name, None)
        wall = time.perf_counter() - self.began - started
        print(
            f"{name}: {'done' if returncode == 0 else f'FAILED ({returncode})'} in {wall:.0f} s", flush=True
        )
        return Outcome(name, returncode, started, wall, log)

    def stop(self) -> None:
        """Every running job gets SIGTERM (it checkpoints and leaves); no waiting job starts."""
        with self.lock:
            self.stopping = True
            running = list(self.running.values())
        for proc in running:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in running:
            proc.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--study", default="paper10")
    parser.add_argument("--lanes", type=int, default=len(os.sched_getaffinity(0)), help="default: the cores")
    parser.add_argument("--logs", type=Path, default=None, help="default: reports/<study>")
    parser.add_argument("--out", type=Path, default=None, help="default: outputs/study-<study>-<stamp>")
    parser.add_argument(
        "--store", default=None, help="the MLflow store (default: MLFLOW_TRACKING_URI, else ./mlflow.db)"
    )
    args = parser.parse_args(argv)
    try:
        check_name("study", args.study, "a study name")
        if args.store:
            os.environ.pop("MLFLOW_TRACKING_URI", None)  # --store wins
        store = resolve_tracking_uri(args.store, key="--store")
        prepare_store(store)  # created once, before the jobs open it at the same time
        os.environ["MLFLOW_TRACKING_URI"] = store  # every job's store, as parsed
        queue = Queue(args.lanes, (args.logs or Path("reports") / args.study).resolve())
    except ConfigError as err:
        print(f"dqnrepro.study: {err}", file=sys.stderr)
        return 2
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out = (args.out or Path("outputs") / f"study-{args.study}-{stamp}").resolve()
    print(f"{len(PAPER10)} jobs on {queue.lanes} lanes; each job's log in {queue.logs}/<job>.log", flush=True)
    signal.signal(signal.SIGTERM, _stop_requested)
    try:
        outcomes = queue.run([(job.name, job.command(args.study, out)) for job in PAPER10])
    except KeyboardInterrupt:
        print("stopped: each running job checkpointed; its log names the resume=... that continues it")
        return 130
    failed = [o for o in outcomes if o.returncode != 0]
    for o in failed:
        print(f"{o.name} failed ({o.returncode}); the end of {o.log}:\n" + _tail(o.log), file=sys.stderr)
    total = time.perf_counter() - queue.began
    print(f"{len(outcomes) - len(failed)} of {len(outcomes)} jobs finished in {total:.0f} s")
    return 1 if failed else 0


def _stop_requested(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # the queue then stops every running job


def _tail(path: Path, lines: int = 40) -> str:
    return "\n".join(path.read_text(errors="replace").splitlines()[-lines:]) if path.is_file() else ""


if __name__ == "__main__":
    from dqnrepro.uris import credentials_to_environment  # a store's password off the command line

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)
    sys.exit(main())
