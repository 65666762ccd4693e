"""One pilot of ``plan=true`` (``plan.py``): the real loop of one job for a few seconds, each phase timed.

    python -m dqnrepro.pilot --out pilot.json --scratch DIR --seconds 6 --launched T -- <overrides>

The job is composed from ``conf/`` with its overrides and prepared as training prepares it (the
components built, the memory estimate made, its runs started), but in a scratch folder and a scratch
SQLite store that the plan removes, learning from the first full batch (so a few seconds see updates
too) and without checkpoints or videos. The loop is ``train.train_job`` itself, observed (``PhaseTimer``,
an ``observers.LoopObserver``: nothing is wrapped or replaced): the iterations and their env steps, each
gradient update with its sampling and priorities, and the checkpoint of the stop that ends the pilot
(SIGUSR2 after ``--seconds``, which checkpoints as a pre-emption does: a checkpoint holds the whole
replay, so its size does not grow with the fill). Then one periodic and one final evaluation episode are
timed apart (the evaluator counts its env steps). Writes ``plan.Shape`` (the real job's schedule) and
``plan.Timings``.
"""

# ruff: noqa: E402  (MLflow's process starts before the imports below, as in a training job)
from __future__ import annotations

import sys

from dqnrepro import fast

if __name__ == "__main__" and not fast.off_in(sys.argv[1:]):
    from dqnrepro.fast import tracker_process

    tracker_process.prestart()

import argparse
import math
import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir

from dqnrepro.build import Components
from dqnrepro.collection import collector_of
from dqnrepro.config.schema import TopLevel
from dqnrepro.config.validation import validate
from dqnrepro.config_files import CONF_DIR
from dqnrepro.job import Job, prepare_job
from dqnrepro.launch_time import Shape, Timings
from dqnrepro.learners import UpdateStats
from dqnrepro.lifecycle import TrainingInterrupted
from dqnrepro.observers import LoopObserver
from dqnrepro.plan import as_json
from dqnrepro.state import LoopState
from dqnrepro.train import train_job


class PhaseTimer(LoopObserver):
    """The pilot's observer of the loop (``observers.py``): seconds and calls of the updates and the
    checkpoints, the iterations, the env steps and ended episodes, and where the loop stood at each
    iteration (the steady state is read from the pilot's second half). The first env step starts the
    countdown to the stop (``stop_after``)."""

    def __init__(self, stop_after: Callable[[], None]) -> None:
        self.stop_after = stop_after
        self.first_step: float | None = None  # wall clock (time.time) of the first env step
        self.iterations = self.env_steps = self.ended_episodes = 0
        self.update_s, self.updates = 0.0, 0
        self.checkpoint_s, self.checkpoints = 0.0, 0
        self.marks: list[tuple[float, float, int]] = []  # (time, update seconds so far, updates so far)
        self._began = 0.0

    def on_env_step_start(self, state: LoopState) -> None:
        if self.first_step is None:
            self.first_step = time.time()
            self.stop_after()
        self.marks.append((time.perf_counter(), self.update_s, self.updates))

    def on_env_step_end(self, state: LoopState, done: np.ndarray) -> None:
        self.iterations += 1
        self.ended_episodes += int(np.count_nonzero(done))
        self.env_steps += int(np.size(done))

    def on_update_start(self, state: LoopState) -> None:
        self._began = time.perf_counter()

    def on_update_end(self, state: LoopState, stats: UpdateStats) -> None:
        self.update_s += time.perf_counter() - self._began
        self.updates += 1

    def on_checkpoint_start(self, state: LoopState) -> None:
        self._began = time.perf_counter()

    def on_checkpoint_end(self, state: LoopState, path: Path) -> None:
        self.checkpoint_s += time.perf_counter() - self._began
        self.checkpoints += 1


def pilot_overrides(overrides: list[str], scratch: Path, learn_early: list[str]) -> list[str]:
    return [
        *overrides,
        f"tracking_uri=sqlite:///{scratch}/mlflow.db",
        f"output_dir={scratch}/job",
        "resume=null",
        "plan=false",
        "logging.progress=false",
        "checkpoint.every_env_steps=null",
        "eval.video=false",
        "eval.every_env_steps=null",
        "budget.stop_when_solved=false",
        "budget.episodes=null",
        "budget.env_steps=1000000000",
        *learn_early,
    ]


def shape_of(settings, components: Components, real_starts: int) -> Shape:
    updates = components.collector.updates
    limit = components.evaluator.envs[0].spec.max_episode_steps if components.evaluator.envs[0].spec else None
    b = settings.budget
    return Shape(
        agents=settings.num_seeds,
        rows=settings.rows,
        envs=components.spec.num_envs,
        budget_steps=b.env_steps,
        budget_episodes=b.episodes,
        stop_when_solved=bool(b.stop_when_solved),
        update_every=updates.every,
        update_starts=real_starts,
        update_steps=updates.steps,
        eval_every=settings.eval.every_env_steps,
        eval_episodes=settings.eval.episodes,
        max_episode_steps=int(limit or 27_000),  # ALE's own cut: 108,000 frames, 27,000 agent steps
        checkpoint_every=settings.checkpoint.every_env_steps,
    )


def timed_evaluation(components: Components, rows: int, epsilon: float) -> tuple[float, float, float]:
    """A greedy episode on each evaluation env (``eval.envs`` per agent, at once) with every row at once
    (a periodic evaluation), then with the first agent alone (a final one): seconds per agent env step of
    each, and the mean episode length."""
    evaluator = components.evaluator
    agents, before, envs = list(range(rows)), evaluator.env_steps, evaluator.envs_per_agent
    began = time.perf_counter()
    evaluator.run(components.learner, agents, agents, envs, epsilon)
    periodic_s, periodic_steps = time.perf_counter() - began, evaluator.env_steps - before
    began = time.perf_counter()
    evaluator.run(components.learner, [0], [0], envs, epsilon)
    final_s, final_steps = time.perf_counter() - began, evaluator.env_steps - before - periodic_steps
    return periodic_s / max(1, periodic_steps), final_s / max(1, final_steps), periodic_steps / (rows * envs)


def run_pilot(overrides: list[str], scratch: Path, seconds: float, launched: float) -> str:
    return time_pilot(*prepare_pilot(overrides, scratch), seconds, launched)


def time_pilot(
    job: Job, components: Components, settings: TopLevel, shape: Shape, seconds: float, launched: float
) -> str:
    """The prepared job's loop for ``seconds`` after its first env step, observed; then its evaluations
    timed. Returns the pilot's JSON (``plan.as_json``)."""
    stop_at: list[float] = []

    def stop() -> None:
        stop_at.append(time.perf_counter())
        _stop()

    def stop_after() -> None:  # SIGUSR2 after ``seconds``: the loop checkpoints and leaves, as pre-empted
        timer = threading.Timer(seconds, stop)
        timer.daemon = True
        timer.start()

    timer = PhaseTimer(stop_after)
    loop_began = time.perf_counter()
    try:
        train_job(job, components, [timer])
    except TrainingInterrupted:
        pass
    finally:
        for lock in job.locks:
            lock.release()
    ended = time.perf_counter()
    iteration_s, update_s = steady_state(timer, (stop_at[0] if stop_at else ended) - loop_began)
    periodic, final, eval_len = timed_evaluation(components, settings.rows, settings.eval.epsilon)
    timings = Timings(
        startup_s=(timer.first_step or time.time()) - launched,
        iteration_s=iteration_s,
        update_s=update_s,
        periodic_eval_step_s=periodic,
        final_eval_step_s=final,
        checkpoint_s=timer.checkpoint_s / max(1, timer.checkpoints),
        train_episode_steps=timer.env_steps / timer.ended_episodes if timer.ended_episodes else math.nan,
        eval_episode_steps=eval_len,
        memory_bytes=components.memory_bytes,
        iterations=timer.iterations,
        updates=timer.updates,
    )
    components.envs.close()
    return as_json(shape, timings)


def prepare_pilot(overrides: list[str], scratch: Path) -> tuple[Job, Components, TopLevel, Shape]:
    """The job as training prepares it, in the scratch folder and store, under the collector's overrides
    that make a few seconds see learning; with the real job's schedule (``plan.Shape``)."""
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        real = compose("train", overrides=[*overrides, "plan=false"])
        settings = validate(real)
        learn_early, real_starts = collector_of(real.replay.get("_target_")).pilot_schedule(settings)
        piloted = pilot_overrides(overrides, scratch, learn_early)
        cfg = compose("train", overrides=piloted)
    job, components = prepare_job(cfg, piloted)
    return job, components, settings, shape_of(settings, components, real_starts)


def steady_state(timer: PhaseTimer, loop_s: float) -> tuple[float, float]:
    """Seconds per iteration (updates left out) and per update over the pilot's second half, past the
    first calls' warm-up (allocations, caches); the whole pilot's averages if the half saw no update."""
    marks = timer.marks
    whole = ((loop_s - timer.update_s) / max(1, timer.iterations), timer.update_s / max(1, timer.updates))
    if len(marks) < 20:
        return whole
    (t0, u0, c0), (t1, u1, c1) = marks[len(marks) // 2], marks[-1]
    if c1 == c0:
        return whole
    return ((t1 - t0) - (u1 - u0)) / (len(marks) - 1 - len(marks) // 2), (u1 - u0) / (c1 - c0)


def _stop() -> None:
    os.kill(os.getpid(), signal.SIGUSR2)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--scratch", type=Path, required=True)
    parser.add_argument("--seconds", type=float, default=4.0)
    parser.add_argument("--launched", type=float, default=time.time())
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    args.out.write_text(run_pilot(args.overrides, args.scratch, args.seconds, args.launched))


if __name__ == "__main__":
    main()
