"""One pilot of ``plan=true`` (``plan.py``): the real loop of one job for a few seconds, each phase timed.

    python -m dqnrepro.pilot --out pilot.json --scratch DIR --seconds 6 --launched T -- <overrides>

The job is composed from ``conf/`` with its overrides and prepared as training prepares it (the
components built, the memory estimate made, its runs started), but in a scratch folder and a scratch
SQLite store that the plan removes, learning from the first full batch (so a few seconds see updates
too) and without checkpoints or videos. The loop is ``train.train_job`` itself; only the calls it makes are
timed, by wrapping them: the env steps (the iterations), the learner's updates with the replay's
sampling and priorities, and the checkpoint of the stop that ends the pilot (SIGUSR2 after
``--seconds``, which checkpoints as a pre-emption does: a checkpoint holds the whole replay, so its
size does not grow with the fill). Then one periodic and one final evaluation
episode are timed apart. Writes ``plan.Shape`` (the real job's schedule) and ``plan.Timings``.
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
from dqnrepro.checkpointer import PopulationCheckpointer
from dqnrepro.config.validation import validate
from dqnrepro.config_files import CONF_DIR
from dqnrepro.job import prepare_job
from dqnrepro.lifecycle import TrainingInterrupted
from dqnrepro.plan import Shape, Timings, as_json
from dqnrepro.rollout import RolloutStore
from dqnrepro.train import train_job


class Stopwatch:
    """Seconds and calls of the wrapped functions, by phase."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self.first_step: float | None = None

    def wrap(self, phase: str, fn: Callable, count: bool = True) -> Callable:
        def timed(*args, **kwargs):
            began = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[phase] = self.seconds.get(phase, 0.0) + time.perf_counter() - began
                if count:
                    self.calls[phase] = self.calls.get(phase, 0) + 1

        return timed


def pilot_overrides(overrides: list[str], scratch: Path, batch_size: int, rollout: bool) -> list[str]:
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
        *([] if rollout else [f"agent.learning_starts={batch_size}"]),
    ]


def shape_of(settings, components: Components, real_starts: int) -> Shape:
    updates = components.updates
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
    """One greedy episode with every row at once (a periodic evaluation), then one with the first agent
    alone (a final one): seconds per agent env step of each, and the mean episode length."""
    steps = [0]

    def counting(step: Callable) -> Callable:
        def stepped(action):
            steps[0] += 1
            return step(action)

        return stepped

    for env in components.evaluator.envs:
        env.step = counting(env.step)  # type: ignore[method-assign]
    agents = list(range(rows))
    began = time.perf_counter()
    components.evaluator.run(components.learner, agents, agents, 1, epsilon)
    periodic_s, periodic_steps = time.perf_counter() - began, steps[0]
    began = time.perf_counter()
    components.evaluator.run(components.learner, [0], [0], 1, epsilon)
    final_s, final_steps = time.perf_counter() - began, steps[0] - periodic_steps
    return periodic_s / max(1, periodic_steps), final_s / max(1, final_steps), periodic_steps / rows


def run_pilot(overrides: list[str], scratch: Path, seconds: float, launched: float) -> str:
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        real = compose("train", overrides=[*overrides, "plan=false"])
        settings = validate(real)
        rollout = "rollout" in str(real.replay.get("_target_", "")).lower()
        piloted = pilot_overrides(overrides, scratch, settings.agent.batch_size, rollout)
        cfg = compose("train", overrides=piloted)
    job, components = prepare_job(cfg, piloted)
    shape = shape_of(settings, components, settings.agent.learning_starts)
    if isinstance(components.replay, RolloutStore):
        shape.update_starts = components.updates.starts
    watch = Stopwatch()
    envs, learner, replay = components.envs, components.learner, components.replay
    step = envs.step
    stop_at: list[float] = []
    ended_episodes, env_steps = [0], [0]
    marks: list[tuple[float, float, int]] = []  # (time, update seconds so far, updates so far)

    def first_step(actions):
        if watch.first_step is None:
            watch.first_step = time.time()
            timer = threading.Timer(seconds, lambda: (stop_at.append(time.perf_counter()), _stop()))
            timer.daemon = True
            timer.start()
        # where the loop stands at each iteration: the steady state is read from the pilot's second half
        marks.append((time.perf_counter(), watch.seconds.get("update", 0.0), watch.calls.get("update", 0)))
        result = step(actions)
        ended_episodes[0] += int(np.count_nonzero(result[2] | result[3]))
        env_steps[0] += int(np.size(result[2]))
        return result

    envs.step = watch.wrap("iteration", first_step)  # type: ignore[method-assign]
    learner.update = watch.wrap("update", learner.update)  # type: ignore[method-assign]
    replay.sample = watch.wrap("update", replay.sample, count=False)  # type: ignore[method-assign]
    replay.update_priorities = watch.wrap("update", replay.update_priorities, count=False)  # type: ignore[method-assign]
    PopulationCheckpointer.save = watch.wrap("checkpoint", PopulationCheckpointer.save)  # type: ignore[method-assign]
    loop_began = time.perf_counter()
    try:
        train_job(job, components)
    except TrainingInterrupted:
        pass
    finally:
        for lock in job.locks:
            lock.release()
    ended = time.perf_counter()
    saves = watch.calls.get("checkpoint", 0)
    checkpoint_s = watch.seconds.get("checkpoint", 0.0) / max(1, saves)
    iterations, updates = watch.calls.get("iteration", 0), watch.calls.get("update", 0)
    iteration_s, update_s = steady_state(marks, (stop_at[0] if stop_at else ended) - loop_began, watch)
    periodic, final, eval_len = timed_evaluation(components, settings.rows, settings.eval.epsilon)
    timings = Timings(
        startup_s=(watch.first_step or time.time()) - launched,
        iteration_s=iteration_s,
        update_s=update_s,
        periodic_eval_step_s=periodic,
        final_eval_step_s=final,
        checkpoint_s=checkpoint_s,
        train_episode_steps=env_steps[0] / ended_episodes[0] if ended_episodes[0] else math.nan,
        eval_episode_steps=eval_len,
        memory_bytes=components.memory_bytes,
        iterations=iterations,
        updates=updates,
    )
    components.envs.close()
    return as_json(shape, timings)


def steady_state(
    marks: list[tuple[float, float, int]], loop_s: float, watch: Stopwatch
) -> tuple[float, float]:
    """Seconds per iteration (updates left out) and per update over the pilot's second half, past the
    first calls' warm-up (allocations, caches); the whole pilot's averages if the half saw no update."""
    iterations, updates = watch.calls.get("iteration", 0), watch.calls.get("update", 0)
    update_total = watch.seconds.get("update", 0.0)
    whole = ((loop_s - update_total) / max(1, iterations), update_total / max(1, updates))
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
