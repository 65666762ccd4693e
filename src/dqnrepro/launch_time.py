"""What a launch will take, counted from its pilots' measurements: each job phase by phase from its own
schedule, never as a pilot's steps per second times the budget.

    Shape                       what a job's schedule holds: who trains, for how long, when it learns,
                                evaluates and saves (a pilot writes it, from the real job)
    Timings                     what a pilot measured, in seconds (and the job's memory estimate)
    Estimate                    a wall time as (low, point, high), the point's seconds by phase, why a range
    job_seconds(shape, t, steps, eval_steps)   one job's seconds by phase for given env steps per agent
    steps_range(shape, t, ledger_steps)        each agent's env steps: (low, point, high)
    estimate(shape, t, ledger_steps)           a job's ``Estimate``, with ``why_wide`` its range said
    ledger_steps(variant_hash)  the env steps the ledger's agents of these settings took
    launch_seconds(jobs, lanes) the launch's wall time, its jobs started in Hydra's order as lanes come free
    launch_estimate(jobs, lanes)               the launch's ``Estimate`` from its jobs' (in Hydra's order)
    search_estimate(corners, trials, lanes)    an Optuna search's ``Estimate`` from its corners'

A job's phases: start-up (imports, building, the store, the runs), the loop's iterations (acting, env
steps, storing, target updates, logging), the gradient updates from ``learning_starts`` on at the update
cadence, the periodic and final greedy evaluations (their episode lengths between the pilot's and the
env's limit), and the checkpoints. A budget the agent may end early (``budget.stop_when_solved``) or one
in episodes gives a range, centred on the ledger's rows of the same settings (``results/agents.csv``)
where there are some.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

LEDGER_AGENTS = Path(__file__).resolve().parents[2] / "results" / "agents.csv"


@dataclass
class Shape:
    """What a job's schedule holds: who trains, for how long, when it learns, evaluates and saves."""

    agents: int  # K seeds
    rows: int  # S trained at once
    envs: int  # E per agent
    budget_steps: int | None  # per agent
    budget_episodes: int | None
    stop_when_solved: bool
    update_every: int
    update_starts: int
    update_steps: int  # gradient updates per learning phase
    eval_every: int | None
    eval_episodes: int
    max_episode_steps: int
    checkpoint_every: int | None


@dataclass
class Timings:
    """What a pilot measured, in seconds."""

    startup_s: float  # the process's start to its loop's first step
    iteration_s: float  # one loop iteration (S rows x E envs), learning, evaluation and checkpoints left out
    update_s: float  # one gradient update of the due rows (sampling and priorities included)
    periodic_eval_step_s: float  # one agent's env step in a periodic evaluation (every row at once)
    final_eval_step_s: float  # one agent's env step in its final evaluation (one agent at a time)
    checkpoint_s: float  # writing the checkpoint the pilot ended with (its metrics flushed first)
    train_episode_steps: float  # the pilot's mean training episode length (env steps; nan: none ended)
    eval_episode_steps: float  # the pilot's mean greedy episode length
    memory_bytes: int  # the memory estimate (memory.check_memory)
    iterations: int
    updates: int


@dataclass
class Estimate:
    low: float
    point: float
    high: float
    parts: dict[str, float]  # the point's seconds by phase
    why: str = ""  # what makes the range wide, and where its point comes from

    def scaled(self, factor: float) -> Estimate:
        return Estimate(self.low * factor, self.point * factor, self.high * factor, self.parts, self.why)


def job_seconds(shape: Shape, t: Timings, steps: float, eval_steps: float) -> dict[str, float]:
    """One job's seconds by phase when each agent takes ``steps`` env steps and a greedy episode lasts
    ``eval_steps``: start-up, the loop's iterations, the gradient updates, evaluations, checkpoints."""
    K, S, E = shape.agents, shape.rows, shape.envs
    waves = K / S  # with S < K rows, each row trains K / S agents one after another
    iterations = math.ceil(steps / E) * waves
    # a phase is due when an iteration's E env steps cross a multiple of the cadence: at most one each
    phases = max(0.0, steps - shape.update_starts) // max(shape.update_every, E)
    periodic = (steps // shape.eval_every) if shape.eval_every else 0
    # a checkpoint holds the whole preallocated replay: each costs what the pilot's did
    checkpoints = (iterations * E // shape.checkpoint_every) if shape.checkpoint_every else 0
    return {
        "start-up": t.startup_s,
        "acting": iterations * t.iteration_s,
        "learning": phases * shape.update_steps * waves * t.update_s,
        "evaluation": K
        * shape.eval_episodes
        * eval_steps
        * (periodic * t.periodic_eval_step_s + t.final_eval_step_s),
        "checkpoints": checkpoints * t.checkpoint_s,
    }


def steps_range(shape: Shape, t: Timings, ledger_steps: Sequence[float]) -> tuple[float, float, float]:
    """Each agent's env steps: (low, point, high). A fixed budget is itself; one the agent may end early
    runs from its first possible stop to the budget, centred on the ledger's rows of the same settings."""
    episode = t.train_episode_steps if math.isfinite(t.train_episode_steps) else shape.max_episode_steps
    high = float(shape.budget_steps) if shape.budget_steps else math.inf
    if shape.budget_episodes:
        high = min(high, shape.budget_episodes * shape.max_episode_steps)
    if not shape.stop_when_solved and not shape.budget_episodes:
        return high, high, high
    low = float(max(shape.update_starts, shape.eval_every or 0)) if shape.stop_when_solved else 0.0
    if shape.budget_episodes:
        low = max(low, min(high, shape.budget_episodes * episode))
    low = min(low, high)
    if ledger_steps:
        ordered = sorted(min(high, s) for s in ledger_steps)
        return low, ordered[len(ordered) // 2], high
    return low, (low + high) / 2, high


def estimate(shape: Shape, t: Timings, ledger_steps: Sequence[float] = ()) -> Estimate:
    """A job's wall time as (low, point, high), the point's phases kept to be shown."""
    low_steps, point_steps, high_steps = steps_range(shape, t, ledger_steps)
    short = min(t.eval_episode_steps, shape.max_episode_steps) if math.isfinite(t.eval_episode_steps) else 1
    long = float(shape.max_episode_steps)
    parts = job_seconds(shape, t, point_steps, (short + long) / 2)
    low = sum(job_seconds(shape, t, low_steps, short).values())
    high = sum(job_seconds(shape, t, high_steps, long).values())
    return Estimate(low, sum(parts.values()), high, parts, why_wide(shape, short < long, len(ledger_steps)))


def why_wide(shape: Shape, evals_vary: bool, ledger_rows: int) -> str:
    """What a job's range runs between, said beside it."""
    reasons = []
    if shape.stop_when_solved:
        reasons.append("an agent may stop at its first evaluation at the bar (budget.stop_when_solved)")
    if shape.budget_episodes:
        reasons.append("the budget is in episodes, whose length learning decides")
    if evals_vary:
        reasons.append("greedy evaluation episodes last between the pilot's length and the env's limit")
    if not reasons:
        return ""
    if not (shape.stop_when_solved or shape.budget_episodes):  # the steps are fixed: no ledger is read
        centre = "the point is midway"
    elif ledger_rows:
        centre = f"the point is the median of {ledger_rows} ledger row(s) of these settings"
    else:
        centre = "the point is midway (no ledger row of these settings)"
    return "; ".join(reasons) + "; " + centre


def launch_seconds(jobs: Sequence[float], lanes: int) -> float:
    """The launch's wall time when ``jobs`` (seconds each, in Hydra's order) start as lanes come free."""
    free = [0.0] * max(1, lanes)
    for seconds in jobs:
        lane = free.index(min(free))
        free[lane] += seconds
    return max(free)


def launch_estimate(jobs: Sequence[Estimate], lanes: int) -> Estimate:
    """The launch's wall time when its jobs (their estimates, in Hydra's order) start as lanes come free."""
    return Estimate(
        launch_seconds([e.low for e in jobs], lanes),
        launch_seconds([e.point for e in jobs], lanes),
        launch_seconds([e.high for e in jobs], lanes),
        {},
    )


def search_estimate(corners: Sequence[Estimate], trials: int, lanes: int) -> Estimate:
    """An Optuna search's wall time: ``trials`` trials, ``lanes`` at a time, each between its corners'."""
    return Estimate(
        min(e.low for e in corners) * math.ceil(trials / lanes),
        sum(e.point for e in corners) / len(corners) * math.ceil(trials / lanes),
        max(e.high for e in corners) * math.ceil(trials / lanes),
        {},
    )


def ledger_steps(variant_hash: str, ledger: Path = LEDGER_AGENTS) -> list[float]:
    """The env steps that the ledger's agents of these settings took (none: an empty list)."""
    if not ledger.is_file():
        return []
    with ledger.open(newline="") as f:
        rows = [
            r
            for r in csv.DictReader(f)
            if r.get("variant_hash") == variant_hash and r.get("peer") == "dqnrepro"
        ]
    return [float(r["env_steps"]) for r in rows if r.get("env_steps")]
