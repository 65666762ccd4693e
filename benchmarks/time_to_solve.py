"""What a solved seed costs: whole processes, start-up included, 20 fixed seeds per row, on this machine.

    python benchmarks/time_to_solve.py                      # every row; `make bench` runs it last
    python benchmarks/time_to_solve.py --rows cartpole_tuned,cartpole_tuned_stop --seeds 4
    python benchmarks/time_to_solve.py --resume             # keep the rows' seeds already measured here

Each seed is one process (``python -m dqnrepro.train ... num_seeds=1``, or Stable-Baselines3's DQN with
RL Zoo's settings through ``benchmarks/zoo.py``), two at a time (both cores busy, as a study runs);
a row of ONE_PROCESS trains its seeds as populations (all 20 in one process, or 10 per process), each
seed charged the process's core seconds over 20. A process's CPU time is its own and every process it
started (the MLflow process included: this script is their subreaper, so orphans are waited for and
counted), read from ``getrusage``. Per row: seeds
solved (final greedy evaluation of 10 episodes >= Gymnasium's reward_threshold) with a 95% Wilson
interval, core-seconds per solved seed (every seed's process CPU time over the solved seeds' count),
the median time to solve (a dqnrepro agent's core seconds until its first periodic greedy evaluation
reached the threshold, evaluation included, plus its process's time outside the loop, i.e. start-up
and shutdown; its whole process where no periodic evaluation ran), and the median process wall time.

Results go to ``benchmarks/results/time_to_solve.csv`` (one line per row and seed, with the CPU and
the commit) and ``benchmarks/results/time_to_solve.md``; docs/performance.md quotes the table.
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from measure import cpu_name  # benchmarks/ is this script's folder, so on sys.path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
SEEDS = list(range(2000, 2020))  # fixed before the first run; no search or check used them
STOP = ["budget.stop_when_solved=true", "eval.every_env_steps=2500"]
ROWS: dict[str, list[str] | None] = {  # None: the peer
    "cartpole_tuned": ["+experiment=cartpole_tuned"],
    "cartpole_tuned_stop": ["+experiment=cartpole_tuned", *STOP],
    # the best E of the pilot (--pilot; docs/performance.md): four envs, four updates per iteration (one
    # per env step, as the preset), tau for four env steps' worth of the preset's soft update
    "cartpole_tuned_e4_stop": [
        "+experiment=cartpole_tuned",
        "env.num_envs=4",
        "agent.gradient_steps=4",
        "target_update.tau=0.0776",
        *STOP,
    ],
    "cartpole": ["+experiment=cartpole"],
    "cartpole_k20": ["+experiment=cartpole"],
    "cartpole_corrected": ["+experiment=cartpole_corrected"],
    "cartpole_pqn": ["+experiment=cartpole_pqn"],
    "cartpole_pqn_k10": ["+experiment=cartpole_pqn"],
    "sb3_dqn_rl_zoo": None,
}
# rows whose seeds train together, N consecutive seeds as one population per process (None: every seed
# of the run in one): each seed's line holds its share of its process's core seconds (over its seeds)
ONE_PROCESS: dict[str, int | None] = {"cartpole_k20": None, "cartpole_pqn_k10": 10}
# `--pilot`: the envs per agent tried on seeds of their own before the table's run picked its best E
PILOT_SEEDS = [500, 501, 502, 503]
PILOT_ROWS: dict[str, list[str] | None] = {
    f"e{e}_gs{g}_stop": [
        "+experiment=cartpole_tuned",
        f"env.num_envs={e}",
        f"agent.gradient_steps={g}",
        *STOP,
    ]
    for e, g in ((1, 1), (4, 2), (4, 4), (8, 4))
}
# a soft target update every iteration moves tau per E env steps: 1 - (1 - 0.02)^E keeps the preset's
# pace per env step (and per update, with E updates per iteration)
PILOT_ROWS.update(
    {
        f"e{e}_gs{e}_tau_stop": [
            "+experiment=cartpole_tuned",
            f"env.num_envs={e}",
            f"agent.gradient_steps={e}",
            f"target_update.tau={1 - 0.98**e:.4f}",
            *STOP,
        ]
        for e in (4, 8)
    }
)
FIELDS = [
    "row",
    "seed",
    "cpu",
    "commit",
    "wall_s",
    "process_core_s",
    "final_eval",
    "solved",
    "env_steps",
    "agent_core_s",
    "time_to_solve_env_steps",
    "time_to_solve_core_s",
]


def commit() -> str:
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "src", "conf"], cwd=ROOT, capture_output=True, text=True
    )
    return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def measure(command: list[str]) -> None:
    """Run ``command``, wait for it and for every process it left behind; print its wall and CPU time."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER: orphans are ours to wait for
    start = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while True:  # the MLflow process may outlive the job by a moment
        try:
            os.wait()
        except ChildProcessError:
            break
    wall = time.perf_counter() - start
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(
        json.dumps(
            {
                "rc": proc.returncode,
                "wall_s": wall,
                "core_s": usage.ru_utime + usage.ru_stime,
                "stderr": proc.stderr[-2000:],
            }
        )
    )


def peer(seed: int, study: str, store: str) -> None:
    import zoo

    task = next(t for t in zoo.TASKS if t.name == "cartpole")
    zoo.train_peer("dqn", task, seed, study, store, None)


def run_seeds(row: str, seeds: list[int], store: str, out: Path) -> list[dict]:
    """One process: the peer on one seed, or a dqnrepro job of ``seeds`` (consecutive) as a population."""
    study = f"tts-{row}"
    if ROWS[row] is None:
        [seed] = seeds
        job = [sys.executable, str(Path(__file__)), "peer", str(seed), study, store]
    else:
        job = [
            sys.executable,
            "-m",
            "dqnrepro.train",
            *ROWS[row],
            f"seed={seeds[0]}",
            f"num_seeds={len(seeds)}",
            f"study={study}",
            f"tracking_uri={store}",
            f"output_dir={out / row / f'seed{seeds[0]}'}",
            "logging.progress=false",
            "eval.episodes=10",
        ]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run(
        [sys.executable, str(Path(__file__)), "measure", "--", *job],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    timing = json.loads(done.stdout.strip().splitlines()[-1])
    if timing["rc"] != 0:
        raise RuntimeError(f"{row} seeds {seeds} failed: {timing['stderr']}")
    return [
        {
            "row": row,
            "seed": seed,
            "wall_s": timing["wall_s"],
            "process_core_s": timing["core_s"] / len(seeds),
            **summary_of(store, study, seed),
        }
        for seed in seeds
    ]


def summary_of(store: str, study: str, seed: int) -> dict:
    import mlflow

    client = mlflow.MlflowClient(store)
    runs = client.search_runs(
        [e.experiment_id for e in client.search_experiments()],
        f"tags.study = '{study}' and tags.seed = '{seed}'",
    )
    m = runs[0].data.metrics
    nan = float("nan")
    return {
        "final_eval": m["summary/final_eval_mean"],
        "solved": int(m["summary/final_eval_mean"] >= 475),
        "env_steps": m.get("summary/env_steps", nan),
        "agent_core_s": m.get("summary/core_s", nan),
        "time_to_solve_env_steps": m.get("summary/time_to_solve_env_steps", nan),
        "time_to_solve_core_s": m.get("summary/time_to_solve_core_s", nan),
    }


def table(rows: list[dict], cpu: str) -> str:
    import numpy as np

    sys.path.insert(0, str(ROOT))
    from analysis.statistics import wilson_interval

    lines = [
        f"Time to a solved seed on CartPole-v1, {cpu}, 2 cores (two processes at a time), whole processes:",
        "",
        "| row | overrides | seeds solved [95% Wilson] | core-s per solved seed "
        "| median time to solve (core s) | median process core s | median wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in ROWS:
        d = [r for r in rows if r["row"] == name]
        if not d:
            continue
        k, n = sum(int(r["solved"]) for r in d), len(d)
        low, high = wilson_interval(k, n)
        core = np.array([float(r["process_core_s"]) for r in d])
        outside = core - np.array([float(r["agent_core_s"]) for r in d])  # start-up and shutdown
        tts = []
        for r, extra in zip(d, outside, strict=True):
            if not int(r["solved"]):
                continue
            inside = float(r["time_to_solve_core_s"])
            tts.append(float(r["process_core_s"]) if np.isnan(inside) else inside + extra)
        per_solved = f"{core.sum() / k:.1f}" if k else "n/a (none solved)"
        median_tts = f"{np.median(tts):.1f} ({k}/{n})" if tts else "n/a"
        words = ROWS[name] or ["SB3 DQN, RL Zoo's CartPole-v1 settings"]
        if name in ONE_PROCESS:
            per_process = ONE_PROCESS[name] or n
            words = [*words, f"num_seeds={per_process}"]
        processes = "" if name not in ONE_PROCESS else f" ({-(-n // (ONE_PROCESS[name] or n))} process(es))"
        overrides = f"`{' '.join(words)}`{processes}"
        lines.append(
            f"| {name} | {overrides} | {k}/{n} [{100 * low:.0f}, {100 * high:.0f}]% | {per_solved} | "
            f"{median_tts} | {np.median(core):.1f} | {np.median([float(r['wall_s']) for r in d]):.1f} |"
        )
    return "\n".join(lines) + "\n"


def chunks(seeds: list[int], size: int | None) -> list[list[int]]:
    """The seeds in runs of ``size`` consecutive ones (None: all in one)."""
    size = size or len(seeds)
    return [seeds[i : i + size] for i in range(0, len(seeds), size)]


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "measure":
        return measure(sys.argv[3:])
    if len(sys.argv) > 1 and sys.argv[1] == "peer":
        return peer(int(sys.argv[2]), sys.argv[3], sys.argv[4])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default=",".join(ROWS), help=f"a comma-separated subset of {list(ROWS)}")
    parser.add_argument("--seeds", type=int, default=len(SEEDS), help="the first N of the fixed seeds")
    parser.add_argument("--resume", action="store_true", help="keep what the CSV holds for this CPU")
    parser.add_argument("--lanes", type=int, default=2)
    parser.add_argument("--csv", type=Path, default=RESULTS / "time_to_solve.csv")
    parser.add_argument("--pilot", action="store_true", help=f"PILOT_ROWS on seeds {PILOT_SEEDS}")
    args = parser.parse_args()
    seeds = SEEDS[: args.seeds]
    if args.pilot:
        ROWS.clear()
        ROWS.update(PILOT_ROWS)
        seeds, args.rows = PILOT_SEEDS[: args.seeds], ",".join(PILOT_ROWS)
        if args.csv == RESULTS / "time_to_solve.csv":
            args.csv = RESULTS / "time_to_solve_pilot.csv"
    rows = [r for r in args.rows.split(",") if r]
    unknown = [r for r in rows if r not in ROWS]
    if unknown:
        parser.error(f"unknown rows {unknown}; known: {list(ROWS)}")
    cpu, rev = cpu_name(), commit()
    kept = []
    if args.csv.exists():
        with args.csv.open() as f:
            kept = list(csv.DictReader(f))
    done = {(r["row"], int(r["seed"])) for r in kept if r["cpu"] == cpu} if args.resume else set()
    kept = [r for r in kept if (r["row"], int(r["seed"])) in done or r["cpu"] != cpu or r["row"] not in rows]
    # a population first (its one long process beside the other lane's short ones), rerun whole if any
    # of its seeds is missing
    todo = [
        (row, part)
        for row in rows
        if row in ONE_PROCESS
        for part in chunks(seeds, ONE_PROCESS[row])
        if any((row, s) not in done for s in part)
    ]
    todo += [
        (row, [seed]) for row in rows if row not in ONE_PROCESS for seed in seeds if (row, seed) not in done
    ]
    rerun = {(row, s) for row, job_seeds in todo for s in job_seeds}
    kept = [r for r in kept if r["cpu"] != cpu or (r["row"], int(r["seed"])) not in rerun]
    tmp = Path(tempfile.mkdtemp(prefix="dqnrepro-tts-"))
    store = f"sqlite:///{tmp / 'mlflow.db'}"
    print(f"{len(todo)} processes on {cpu}, {args.lanes} at a time; store {store}", flush=True)

    def write() -> None:
        with args.csv.open("w", newline="") as f:
            writer = csv.DictWriter(f, FIELDS)
            writer.writeheader()
            writer.writerows(sorted(kept, key=lambda r: (list(ROWS).index(r["row"]), int(r["seed"]))))

    with ThreadPoolExecutor(args.lanes) as pool:
        for results in pool.map(lambda job: run_seeds(*job, store, tmp), todo):
            kept.extend({**result, "cpu": cpu, "commit": rev} for result in results)
            write()  # after every process: a stopped run keeps what it measured (--resume goes on)
            for result in results:
                print(
                    f"{result['row']} seed {result['seed']}: eval {result['final_eval']:.1f}, "
                    f"{result['process_core_s']:.1f} core-s, {result['wall_s']:.1f} s wall",
                    flush=True,
                )
    write()
    here = [r for r in kept if r["cpu"] == cpu]
    page = table(here, cpu)
    args.csv.with_suffix(".md").write_text(page)
    print(page)


if __name__ == "__main__":
    main()
