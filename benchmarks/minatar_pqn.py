"""MinAtar PQN's price against an older revision on this machine: ``plan=true``'s estimate of a 5-seed
Breakout job by phase, and a real timed short job, each side in fresh processes, A B A B.

    python benchmarks/minatar_pqn.py --old <revision> [--new <revision>] [--new-overrides "precision=bf16"]

Each side is its revision in a detached ``git worktree`` (its own package and presets; ``--new`` left
out: this working tree), the new side with ``--new-overrides`` added to both jobs (a new side's opt-in
keys: the old side runs the preset as it is). Reported: each side's median plan price and phases,
new/old, and the real job's wall time (``--steps`` env steps of one seed, MLflow off, its final
30-episode evaluation included). Writes ``benchmarks/results/minatar_pqn.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import ROOT, cpu_name  # noqa: E402
from revisions import checkout  # noqa: E402

PRESET = ["+experiment=minatar_pqn"]
PHASES = ("start-up", "acting", "learning", "evaluation", "checkpoints")


def _train(tree: Path, args: list[str], cwd: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", *PRESET, *args],
        cwd=cwd, env=env, capture_output=True, text=True,
    )  # fmt: skip
    if done.returncode != 0:
        raise RuntimeError(f"{args} in {tree} failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    return done.stdout


def plan_price(tree: Path, extra: list[str], cwd: Path) -> dict[str, float]:
    """The 5-seed job's point estimate, seconds by phase (``plan=true``'s "s: start-up 7, ..." part)."""
    out = _train(tree, ["num_seeds=5", "plan=true", *extra], cwd)
    found = re.search(r"\(s: ([^)]*)\)", out)
    if not found:
        raise RuntimeError(f"no phases in the plan's output:\n{out[-2000:]}")
    parts = dict(item.rsplit(" ", 1) for item in found.group(1).split(", "))
    return {phase: float(parts[phase]) for phase in PHASES}


# One real job in this process, its phases timed by an observer of the loop (observers.py: it changes
# nothing): acting (the action choice and the env step), learning (storing, the rollout's targets and
# its updates), evaluation; the rest (logging, checkpoints, start-up) is the whole job's remainder.
TIMED_JOB = """
import json, sys, time
from hydra import compose, initialize_config_dir
from dqnrepro.config_files import CONF_DIR
from dqnrepro.job import prepare_job
from dqnrepro.observers import LoopObserver
from dqnrepro.train import train_job

class Timer(LoopObserver):
    def __init__(self):
        self.s = dict(acting=0.0, learning=0.0, evaluation=0.0)
        self.mark = None
    def on_env_step_end(self, state, done):
        now = time.perf_counter()
        if self.mark is not None:
            self.s["acting"] += now - self.mark
        self.mark = now
    def on_learning_end(self, state, clock):
        self.s["learning"] += time.perf_counter() - self.mark
    def on_evaluation_start(self, state, agents):
        self.began = time.perf_counter()
    def on_evaluation_end(self, state, returns):
        self.s["evaluation"] += time.perf_counter() - self.began
    def on_iteration_end(self, state, clock):
        self.mark = time.perf_counter()

began = time.perf_counter()
overrides = json.loads(sys.argv[1])
with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
    cfg = compose("train", overrides=overrides)
timer = Timer()
train_job(*prepare_job(cfg, overrides), observers=[timer])
print(json.dumps({**timer.s, "job": time.perf_counter() - began}))
"""


def timed_job(tree: Path, extra: list[str], cwd: Path, steps: int) -> dict[str, float]:
    """Seconds of a real one-seed job of ``steps`` env steps (MLflow off, no checkpoints), by phase."""
    args = [*PRESET, f"budget.env_steps={steps}", "logging.mlflow=false", "logging.progress=false"]
    args += ["checkpoint.every_env_steps=null", f"output_dir={cwd / 'job'}", *extra]
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "MLFLOW_DISABLE_TELEMETRY": "true"}
    done = subprocess.run(
        [sys.executable, "-c", TIMED_JOB, json.dumps(args)], cwd=cwd, env=env, capture_output=True, text=True
    )
    if done.returncode != 0:
        raise RuntimeError(f"{args} in {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--old", required=True)
    parser.add_argument("--new", default=None, help="default: the working tree")
    parser.add_argument("--new-overrides", default="", help="added to the new side's jobs")
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "minatar_pqn.md")
    args = parser.parse_args()
    extra = shlex.split(args.new_overrides)
    with tempfile.TemporaryDirectory(prefix="bench-minatar-pqn-") as tmp:
        old, new = checkout(args.old, Path(tmp)), checkout(args.new, Path(tmp))
        sides = {"old": (old, []), "new": (new, extra)}
        prices: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
        walls: dict[str, list[dict[str, float]]] = {"old": [], "new": []}
        try:
            for pair in range(args.pairs):
                for name, (tree, more) in sides.items():
                    work = Path(tmp) / f"{name}{pair}"
                    work.mkdir()
                    prices[name].append(plan_price(tree, more, work))
                    walls[name].append(timed_job(tree, more, work, args.steps))
                    print(f"  pair {pair} {name}: plan {sum(prices[name][-1].values()):.0f} s, "
                          f"job {walls[name][-1]}", flush=True)  # fmt: skip
        finally:
            for tree in {old, new} - {ROOT}:
                remove = ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)]
                subprocess.run(remove, check=False)
    write(args, extra, prices, walls)


def _table(
    title: str, runs: dict[str, list[dict[str, float]]], keys: list[str | None], digits: int
) -> list[str]:
    def med(name: str, key: str | None) -> float:
        return statistics.median(sum(r.values()) if key is None else r[key] for r in runs[name])

    rows = [
        f"| {key or 'whole'} | {med('old', key):.{digits}f} | {med('new', key):.{digits}f} | "
        f"{med('new', key) / max(med('old', key), 1e-9):.2f} |"
        for key in keys
    ]
    return [title, "", "| phase | old | new | new / old |", "|---|---|---|---|", *rows, ""]


def write(args, extra: list[str], prices: dict, jobs: dict) -> None:
    new, day = args.new or "the working tree", time.strftime("%Y-%m-%d")
    text = "\n".join([
        f"# MinAtar PQN: {args.old} against {new} ({cpu_name()}, {day})",
        "",
        f"`python benchmarks/minatar_pqn.py --old {args.old} --new {args.new} "
        f"--new-overrides \"{' '.join(extra)}\" --pairs {args.pairs} --steps {args.steps}`, "
        "A B A B, medians.",
        "",
        *_table(
            "`plan=true`'s price of `+experiment=minatar_pqn num_seeds=5` (Breakout, 10M env steps), "
            "seconds:",
            prices, [*PHASES, None], 0,
        ),
        *_table(
            f"A real job of {args.steps:,} env steps, one seed, timed by phase (its final 30-episode "
            "evaluation included; `job`: the whole process), seconds:",
            jobs, ["acting", "learning", "evaluation", "job"], 1,
        ),
        f"Every pair's job: old {[round(j['job'], 1) for j in jobs['old']]}, "
        f"new {[round(j['job'], 1) for j in jobs['new']]}.",
        "",
    ])  # fmt: skip
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
