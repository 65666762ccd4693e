"""PQN against DQN on MinAtar at equal wall time: each preset's seeds as one population, each job on a
core of its own, both at once, for the same wall-clock time.

    python benchmarks/equal_wall.py                              # 600 s, 5 seeds, Breakout
    python benchmarks/equal_wall.py --seconds 60 --seeds 2       # a short look
    python benchmarks/equal_wall.py --presets minatar_dqn_short   # one more row, on one core

The loop has budgets in env steps, not seconds: each preset first runs a short timed pilot on its core
(its learning included: DQN's with ``agent.learning_starts=0``), whose env steps per second set its
``budget.env_steps`` for ``--seconds`` (start-up left out; the pilot's pace decides, so a job's wall may
differ from ``--seconds``: the table gives the wall each job took). What each preset schedules in
fractions of its budget follows the budget (PQN's epsilon over the first 10%, its lr annealed to 0 over
all of it); DQN's schedule is in frames (epsilon over 100k after a 5k random start, the paper's) and
stays; ``minatar_dqn_short`` is DQN with settings for a short budget (four envs per agent, an update per
four frames, Adam 1e-3, epsilon over its first 10%). Both jobs then train at once, one per core
(``os.sched_setaffinity``), MLflow off, each seed's final greedy evaluation over 30 episodes. Results:
``benchmarks/results/equal_wall.csv`` (one line per preset and seed, with the CPU and the commit) and
``equal_wall.md``; docs/pqn.md quotes it.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from measure import cpu_name  # benchmarks/ is this script's folder, so on sys.path
from time_to_solve import commit

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
SEED = 3000  # the first of the seeds; no search used them
PRESETS = {
    "minatar_dqn": ["+experiment=minatar_dqn"],
    "minatar_pqn": ["+experiment=minatar_pqn"],
    # DQN given a short budget's settings (the MinAtar learning test's): four envs per agent and an
    # update per iteration (per four frames), Adam 1e-3, a 1k-frame random start, target every 500 frames
    "minatar_dqn_short": [
        "+experiment=minatar_dqn",
        "env.num_envs=4",
        "optimizer=adam",
        "optimizer.lr=1e-3",
        "agent.learning_starts=1000",
        "exploration.warmup_steps=1000",
        "target_update.period=500",
    ],
}
DECAY_OVER_TENTH = {"minatar_pqn", "minatar_dqn_short"}  # epsilon over the first 10% of the budget
PILOT = {  # env steps per agent, learning on from the start
    "minatar_dqn": ["budget.env_steps=2000", "agent.learning_starts=0", "exploration.warmup_steps=0"],
    "minatar_pqn": ["budget.env_steps=16384"],  # four rollouts of 128 envs x 32 steps
    "minatar_dqn_short": ["budget.env_steps=4000", "agent.learning_starts=0", "exploration.warmup_steps=0"],
}
FIELDS = ["preset", "seed", "cpu", "commit", "seconds", "env_steps", "wall_s", "final_eval", "eval_std"]


def job(preset: str, core: int, seeds: int, extra: list[str], out: Path) -> tuple[float, str]:
    """One training job pinned to ``core`` (a core is its whole CPU): its wall seconds and its report."""
    command = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        *PRESETS[preset],
        f"seed={SEED}",
        f"num_seeds={seeds}",
        "logging.mlflow=false",
        "logging.progress=false",
        "checkpoint.every_env_steps=null",
        f"output_dir={out}",
        f"hydra.run.dir={out}-hydra",
        *extra,
    ]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_DISABLE_TELEMETRY": "true"}
    start = time.perf_counter()
    done = subprocess.run(
        command,
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        preexec_fn=lambda: os.sched_setaffinity(0, {core}),
    )
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"{preset} failed: {done.stderr[-2000:]}")
    return wall, done.stdout


def loop_seconds(report: str) -> tuple[int, float]:
    """The report's env steps per agent and seconds of training and evaluation."""
    steps, seconds = re.search(r"agent\(s\), (\d+) env steps each, ([0-9.]+) s", report).groups()
    return int(steps), float(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--csv", type=Path, default=RESULTS / "equal_wall.csv")
    parser.add_argument("--presets", default="minatar_dqn,minatar_pqn", help=f"two or one of {list(PRESETS)}")
    args = parser.parse_args()
    cpu, rev, tmp = cpu_name(), commit(), Path(os.environ.get("TMPDIR", "/tmp")) / f"equal-wall-{os.getpid()}"
    cores = sorted(os.sched_getaffinity(0))[:2]
    presets = args.presets.split(",")
    if not 1 <= len(presets) <= len(cores) or any(p not in PRESETS for p in presets):
        parser.error(f"--presets: one or two of {list(PRESETS)}, one per core")

    def pilot(i: int) -> int:
        preset = presets[i]
        _, report = job(preset, cores[i], args.seeds, [*PILOT[preset], "eval.episodes=1"], tmp / f"pilot-{i}")
        steps, seconds = loop_seconds(report)
        budget = int(steps / seconds * args.seconds)
        print(
            f"{preset}: pilot {steps} env steps per agent in {seconds:.1f} s -> budget {budget}", flush=True
        )
        return budget

    with ThreadPoolExecutor(len(presets)) as pool:
        budgets = list(pool.map(pilot, range(len(presets))))

    def train(i: int) -> list[dict]:
        preset, budget = presets[i], budgets[i]
        extra = [f"budget.env_steps={budget}"]
        if preset in DECAY_OVER_TENTH:
            extra.append(f"exploration.decay_steps={max(1, budget // 10)}")  # its first 10%
        wall, report = job(preset, cores[i], args.seeds, extra, tmp / f"run-{i}")
        finals = re.findall(r"seed (\d+): final eval ([-0-9.]+) \+- ([0-9.]+)", report)
        return [
            {
                "preset": preset,
                "seed": int(s),
                "env_steps": budget,
                "wall_s": round(wall, 1),
                "final_eval": float(m),
                "eval_std": float(sd),
            }
            for s, m, sd in finals
        ]

    with ThreadPoolExecutor(len(presets)) as pool:
        rows = [r for part in pool.map(train, range(len(presets))) for r in part]
    for r in rows:
        r.update(cpu=cpu, commit=rev, seconds=args.seconds)
    if args.csv.exists():  # the other presets' lines stay
        with args.csv.open() as f:
            rows = [r for r in csv.DictReader(f) if r["preset"] not in presets] + rows
    with args.csv.open("w", newline="") as f:
        writer = csv.DictWriter(f, FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    page = table(rows, cpu, args.seconds)
    args.csv.with_suffix(".md").write_text(page)
    print(page)


def table(rows: list[dict], cpu: str, seconds: float) -> str:
    import numpy as np

    lines = [
        f"MinAtar Breakout on {cpu}, each preset's budget set by a pilot for {seconds:.0f} s of one core, "
        f"{len({int(r['seed']) for r in rows})} seeds each as one population, the job pinned to one core "
        "(jobs of one run at once, one per core; each line's commit in the CSV); final greedy eval over 30 "
        "episodes:",
        "",
        "| preset | env steps per agent | job wall (s) | final eval per seed | mean | median |",
        "|---|---|---|---|---|---|",
    ]
    for preset in PRESETS:
        d = [r for r in rows if r["preset"] == preset]
        if not d:
            continue
        evals = np.array([float(r["final_eval"]) for r in d])
        lines.append(
            f"| {preset} | {int(d[0]['env_steps']):,} | {float(d[0]['wall_s']):.0f} | "
            f"{', '.join(f'{e:.1f}' for e in evals)} | {evals.mean():.2f} | {np.median(evals):.2f} |"
        )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
