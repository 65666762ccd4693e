"""``plan=true``: what a launch will cost on this machine, said before anything is written.

    python -m dqnrepro.train +experiment=cartpole_tuned num_seeds=10 plan=true
    python -m dqnrepro.train -m +experiment=cartpole seed=0,10 learner=dqn,qr plan=true

    plan_launch(config, multirun)   every job composed and checked, each distinct one piloted, the launch's
                                    time and memory said (``describe``)
    cost_key(resolved)          what sets a job's cost: jobs of the same key share one pilot
    lanes_of(config, mode, jobs)    how many jobs run at once, and on what, as the launcher is configured
    run_pilots(jobs, lanes, seconds)   one pilot per cost key, as many at once as the launch runs jobs
    as_json(shape, timings)     a pilot's result as ``run_pilots`` reads it back
    memory_text(n_bytes)        a memory size as the plan says it

The sweep callback (``sweep.SweepCallback``) calls ``plan_launch`` after its checks before Hydra writes,
and the process exits there: no MLflow store or run, no job folder, no Hydra output. Every job of the
launch is composed and checked as its own run would be (``expansion.jobs_of``: Hydra's basic sweeper's
expansion, or an Optuna search's corners); the jobs are grouped by what sets their cost (``cost_key``)
and each group gets a pilot: the real loop of that job for a few seconds in a process of its own
(``dqnrepro.pilot``, its scratch store and folder in a temporary directory removed after), timing each
phase apart. Pilots run as many at once as the launch runs jobs, so the contention of parallel jobs is
in their numbers. Each job's time is then counted phase by phase from its own schedule and the jobs laid
on the launcher's lanes in Hydra's order (``launch_time``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from dqnrepro.config.variant import settings_text
from dqnrepro.errors import ConfigError
from dqnrepro.expansion import JobRefused, checked_jobs, jobs_of, which_job
from dqnrepro.launch_time import (
    Estimate,
    Shape,
    Timings,
    estimate,
    launch_estimate,
    ledger_steps,
    search_estimate,
)

PILOT_SECONDS = 6.0  # of each pilot's loop, after its start-up (its second half is what it measures)
# keys that change nothing a job costs: one pilot serves every job that differs only in them
FREE_KEYS = ("seed", "study", "tracking_uri", "output_dir", "resume", "plan", "experiment_name")


# ---------------------------------------------------------------- the lanes, and which jobs share a pilot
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


def as_json(shape: Shape, timings: Timings) -> str:
    """A pilot's result (``pilot.py`` writes it) as ``_pilot`` reads it back."""
    return json.dumps({"shape": asdict(shape), "timings": asdict(timings)})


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
    total = launch_estimate([estimates[k][2] for k in keys], lanes)
    if mode == "optuna":
        trials = int(OmegaConf.select(config, "hydra.sweeper.n_trials") or 1)
        total = search_estimate([e[2] for e in estimates.values()], trials, lanes)
        keys = keys[:0]
    return describe(
        config, mode, where, lanes, job_overrides, keys, first, estimates, total, time.perf_counter() - began
    )


# ---------------------------------------------------------------- what the plan says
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


def memory_text(n_bytes: float) -> str:
    """``512 MiB`` below a GiB, ``2.40 GiB`` above: never "0.00 GiB"."""
    return f"{n_bytes / 2**20:.0f} MiB" if n_bytes < 2**30 else f"{n_bytes / 2**30:.2f} GiB"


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
