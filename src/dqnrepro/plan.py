"""``plan=true``: what a launch will cost on this machine, said before anything is written.

    python -m dqnrepro.train +experiment=cartpole_tuned num_seeds=10 plan=true
    python -m dqnrepro.train -m +experiment=cartpole seed=0,10 learner=dqn,qr plan=true

The sweep callback (``sweep.SweepCallback``) calls ``plan_launch`` after its checks before Hydra writes,
and the process exits there: no MLflow store or run, no job folder, no Hydra output. Every job of the
launch is composed and checked as its own run would be (``jobs_of``: Hydra's basic sweeper's expansion,
or an Optuna search's corners); the jobs are grouped by what sets their cost (``cost_key``) and each
group gets a pilot: the real loop of that job for a few seconds in a process of its own
(``dqnrepro.pilot``, its scratch store and folder in a temporary directory removed after), timing each
phase apart. Pilots run as many at once as the launch runs jobs, so the contention of parallel jobs is
in their numbers.

A job's time is then counted phase by phase from its own schedule (``job_seconds``), never as the
pilot's steps per second times the budget: start-up (imports, building, the store, the runs), the loop's
iterations (acting, env steps, storing, target updates, logging), the gradient updates from
``learning_starts`` on at the update cadence, the periodic and final greedy evaluations (their episode
lengths between the pilot's and the env's limit), and the checkpoints. A budget the agent may end
early (``budget.stop_when_solved``) or one in episodes gives a range,
centred on the ledger's rows of the same settings (``results/agents.csv``) where there are some. The jobs
are then laid on the launcher's lanes in Hydra's order (``launch_seconds``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from dqnrepro.config import ConfigError, settings_text
from dqnrepro.expansion import JobRefused, checked_jobs, jobs_of, which_job

PILOT_SECONDS = 6.0  # of each pilot's loop, after its start-up (its second half is what it measures)
LEDGER_AGENTS = Path(__file__).resolve().parents[2] / "results" / "agents.csv"
# keys that change nothing a job costs: one pilot serves every job that differs only in them
FREE_KEYS = ("seed", "study", "tracking_uri", "output_dir", "resume", "plan", "experiment_name")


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


# ---------------------------------------------------------------- a job's time, phase by phase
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


def memory_text(n_bytes: float) -> str:
    """``512 MiB`` below a GiB, ``2.40 GiB`` above: never "0.00 GiB"."""
    return f"{n_bytes / 2**20:.0f} MiB" if n_bytes < 2**30 else f"{n_bytes / 2**30:.2f} GiB"


def launch_seconds(jobs: Sequence[float], lanes: int) -> float:
    """The launch's wall time when ``jobs`` (seconds each, in Hydra's order) start as lanes come free."""
    free = [0.0] * max(1, lanes)
    for seconds in jobs:
        lane = free.index(min(free))
        free[lane] += seconds
    return max(free)


def lanes_of(config: DictConfig, mode: str, jobs: int) -> tuple[int, str]:
    """How many jobs run at once, and on what, as the launcher is configured."""
    if mode == "one run":
        return 1, "this process"
    if mode == "optuna":
        n_jobs = int(OmegaConf.select(config, "hydra.sweeper.n_jobs") or 1)
        return n_jobs, f"Optuna, {n_jobs} trial(s) at a time"
    launcher = str(OmegaConf.select(config, "hydra.launcher._target_") or "")
    cores = os.cpu_count() or 1
    if "joblib" in launcher.lower():
        n_jobs = int(OmegaConf.select(config, "hydra.launcher.n_jobs") or -1)
        n_jobs = n_jobs if n_jobs > 0 else max(1, cores + 1 + n_jobs)  # joblib's -1: every core
        return n_jobs, f"joblib, {n_jobs} job(s) at a time"
    if "submitit" in launcher.lower() or "ray" in launcher.lower():
        parallel = int(OmegaConf.select(config, "hydra.launcher.array_parallelism") or jobs)
        return min(
            parallel, jobs
        ), f"{launcher.rsplit('.', 1)[-1]}, up to {parallel} at once (this CPU's times)"
    return 1, "one job at a time"


def cost_key(resolved: dict) -> str:
    """What sets a job's cost: its resolved config without the keys that change none of it."""
    return settings_text(resolved, FREE_KEYS)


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


# ---------------------------------------------------------------- the pilots
def searched(config: DictConfig) -> list[str]:
    """The launch's own config folders (``--config-dir``) as an override a pilot's compose reads, so a
    preset from one is piloted as it will run."""
    sources = OmegaConf.select(config, "hydra.runtime.config_sources") or []
    mine = [s for s in sources if s.get("provider") == "command-line" and s.get("schema") == "file"]
    folders = [str(s.path) for s in mine]
    return [f"hydra.searchpath=[{','.join(f'file://{f}' for f in folders)}]"] if folders else []


def run_pilots(jobs: dict[str, list[str]], lanes: int, seconds: float) -> dict[str, dict]:
    """One pilot per cost key (its job's overrides), ``lanes`` at a time; a lane with nothing else to run
    repeats a pilot, so each pilot shares the machine as the launch's jobs will."""
    keys = list(jobs)
    at_once = max(1, min(lanes, 2 * (os.cpu_count() or 1)))
    found: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="dqnrepro-plan-") as scratch:
        for start in range(0, len(keys), at_once):
            batch = keys[start : start + at_once]
            fillers = [batch[i % len(batch)] for i in range(at_once - len(batch))]
            todo = [(k, True) for k in batch] + [(k, False) for k in fillers]
            with ThreadPoolExecutor(len(todo)) as pool:
                results = list(pool.map(lambda item: _pilot(item[0], jobs[item[0]], seconds, scratch), todo))
            for (key, kept), result in zip(todo, results, strict=True):
                if kept:
                    found[key] = result
    return found


def _pilot(key: str, overrides: list[str], seconds: float, scratch: str) -> dict:
    folder = Path(tempfile.mkdtemp(dir=scratch))
    out = folder / "pilot.json"
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "DQNREPRO_SWEEP")}
    cmd = [sys.executable, "-m", "dqnrepro.pilot", "--out", str(out), "--scratch", str(folder)]
    cmd += ["--seconds", str(seconds), "--launched", repr(time.time()), "--", *overrides]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    if done.returncode != 0 or not out.is_file():
        last = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise ConfigError(f"plan: the pilot of {' '.join(overrides) or 'the defaults'} failed: {last[0]}")
    return json.loads(out.read_text())


# ---------------------------------------------------------------- the whole plan
def plan_launch(config: DictConfig, multirun: bool, seconds: float = PILOT_SECONDS) -> str:
    """Compose and check every job, pilot each distinct one, and say what the launch will cost."""
    from dqnrepro.identity import variant_hash

    job_overrides, mode = jobs_of(config, multirun)
    lanes, where = lanes_of(config, mode, len(job_overrides))
    keys: list[str] = []
    first: dict[str, list[str]] = {}
    hashes: dict[str, str] = {}
    cost_of: dict[int, str] = {}  # a distinct config (checked_jobs) -> its cost key
    try:
        checked_all = list(checked_jobs(job_overrides))
    except JobRefused as err:
        raise ConfigError(f"{which_job(err, job_overrides)}: {err}") from None
    for checked in checked_all:
        if checked.distinct not in cost_of:
            key = cost_of[checked.distinct] = cost_key(checked.resolved)
            first.setdefault(key, checked.overrides)
            hashes.setdefault(key, variant_hash(checked.resolved))
        keys.append(cost_of[checked.distinct])
    began = time.perf_counter()
    pilots = run_pilots({key: [*o, *searched(config)] for key, o in first.items()}, lanes, seconds)
    estimates = {}
    for key, found in pilots.items():
        shape, timings = Shape(**found["shape"]), Timings(**found["timings"])
        estimates[key] = (shape, timings, estimate(shape, timings, ledger_steps(hashes[key])))
    points = [estimates[k][2].point for k in keys]
    total = Estimate(
        launch_seconds([estimates[k][2].low for k in keys], lanes),
        launch_seconds(points, lanes),
        launch_seconds([estimates[k][2].high for k in keys], lanes),
        {},
    )
    if mode == "optuna":
        trials = int(OmegaConf.select(config, "hydra.sweeper.n_trials") or 1)
        per_trial = [e[2] for e in estimates.values()]
        total = Estimate(
            min(e.low for e in per_trial) * math.ceil(trials / lanes),
            sum(e.point for e in per_trial) / len(per_trial) * math.ceil(trials / lanes),
            max(e.high for e in per_trial) * math.ceil(trials / lanes),
            {},
        )
        keys = keys[:0]
    return describe(
        config, mode, where, lanes, job_overrides, keys, first, estimates, total, time.perf_counter() - began
    )


def describe(
    config: DictConfig,
    mode: str,
    where: str,
    lanes: int,
    job_overrides: list[list[str]],
    keys: list[str],
    first: dict[str, list[str]],
    estimates: dict[str, tuple[Shape, Timings, Estimate]],
    total: Estimate,
    pilot_s: float,
) -> str:
    from dqnrepro.tracking.provenance import machine_state

    machine = machine_state()
    lines = [
        f"plan: {len(job_overrides)} job(s) ({mode}), {len(first)} distinct to pilot, on {where}; "
        f"{machine['cpu_model']}, {machine['cpu_cores']} core(s); pilots took {pilot_s:.0f} s",
    ]
    for key, overrides in first.items():
        shape, t, e = estimates[key]
        count = keys.count(key) if keys else 1
        parts = ", ".join(f"{name} {seconds:.0f}" for name, seconds in e.parts.items())
        lines += [
            f"  {' '.join(overrides) or '(defaults)'}: {count} job(s) x {shape.agents} agent(s), "
            f"{_budget(shape)}",
            f"    one job: {_span(e)} (s: {parts}); memory about {memory_text(t.memory_bytes)}",
        ]
        if e.why and not math.isclose(e.low, e.high, rel_tol=0.02):
            lines.append(f"    why a range: {e.why}")
    if mode == "optuna":
        trials = int(OmegaConf.select(config, "hydra.sweeper.n_trials") or 1)
        lines.append(f"  {trials} trial(s) between these corners of the search space")
    lines.append(f"  the launch: {_span(total)} of wall time")
    at_once = min(lanes, len(job_overrides)) if mode != "optuna" else lanes
    biggest = max(t.memory_bytes for _, t, _ in estimates.values())
    lines.append(f"  memory: about {memory_text(at_once * biggest)} with {at_once} job(s) at once at most")
    lines.append("plan: nothing was trained or written; launch without plan=true")
    return "\n".join(lines)


def _budget(shape: Shape) -> str:
    parts = []
    if shape.budget_steps:
        parts.append(f"{shape.budget_steps:,} env steps")
    if shape.budget_episodes:
        parts.append(f"{shape.budget_episodes:,} episodes")
    if shape.stop_when_solved:
        parts.append("stopping when solved")
    return " or ".join(parts) + " each"


def _span(e: Estimate) -> str:
    fmt = _duration
    if math.isclose(e.low, e.high, rel_tol=0.02):
        return f"about {fmt(e.point)}"
    return f"about {fmt(e.point)} (between {fmt(e.low)} and {fmt(e.high)})"


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "unbounded"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def as_json(shape: Shape, timings: Timings) -> str:
    return json.dumps({"shape": asdict(shape), "timings": asdict(timings)})
