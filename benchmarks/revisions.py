"""Two revisions of dqnrepro against each other on this machine: did a change cost speed?

    python benchmarks/revisions.py --old <git revision> [--new <revision, default: the working tree>]

Each side runs this tree's bench.py cases on its own checkout's package (a detached ``git worktree`` for a
revision), every measurement in a fresh process, alternating old and new (A B A B, ``--pairs`` times),
and reports the median of each side and new/old. Cases: the paper's cadence for one agent with MLflow
on and with ``logging.mlflow=false``, for ten agents in one process, the whole process of a
200-env-step job with MLflow on (start-up), and ``cartpole_tuned`` on ten seeds in two processes (wall
time; also for 10k env steps, a shorter look at the distributional, n-step path); ``--cases`` picks some
by a word of their names. Writes ``benchmarks/results/revisions.md``.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench import startup_wall  # noqa: E402
from measure import ROOT, cpu_name, run_case  # noqa: E402


def checkout(revision: str | None, parent: Path) -> Path:
    """The source tree of ``revision`` (None: this working tree)."""
    if revision is None:
        return ROOT
    tree = parent / revision.replace("/", "_")
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), revision], check=True)
    # Both sides measured by this tree's harness (benchmarks/), each on its own package and presets
    # (bench.py puts its tree's src/ first): a revision whose own scripts no longer run is still timed.
    shutil.copytree(ROOT / "benchmarks", tree / "benchmarks", dirs_exist_ok=True)
    return tree


CASES = {  # name -> (bench.py case, arguments, what is measured)
    "paper cadence K=1, MLflow on: env steps/s": ("dqnrepro_paper", dict(steps=20_000, seeds=1), "rate"),
    "paper cadence K=1, logging.mlflow=false: env steps/s": (
        "dqnrepro_paper",
        dict(steps=20_000, seeds=1, mlflow=False),
        "rate",
    ),
    "paper cadence K=10 in one process: agent-steps/s": (
        "dqnrepro_paper",
        dict(steps=20_000, seeds=10),
        "rate",
    ),
    "start-up, a whole 200-env-step job with MLflow on: 1 / wall s": ("startup", {}, "wall"),
    "cartpole_tuned, 10 seeds in 2 processes: 1 / wall s": (
        "dqnrepro_tuned",
        dict(seeds=10, steps=0),
        "wall",
    ),
    "cartpole_tuned (C51, 3-step replay), 10 seeds in 2 processes, 10k env steps: 1 / wall s": (
        "dqnrepro_tuned",
        dict(seeds=10, steps=10_000),
        "wall",
    ),
}


def speed(result: dict, kind: str) -> float:
    return result["agent_steps"] / result["wall_s"] if kind == "rate" else 1.0 / result["wall_s"]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--old", required=True)
    parser.add_argument("--new", default=None, help="default: the working tree")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--cases", default="", help="comma-separated words: only the cases naming one")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "revisions.md")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-revisions-"))
    trees = {"old": checkout(args.old, work), "new": checkout(args.new, work)}
    store = f"sqlite:///{work / 'mlflow.db'}"
    rows = []
    try:
        chosen = [w.strip() for w in args.cases.split(",") if w.strip()]
        for name, (case, kwargs, kind) in CASES.items():
            if chosen and not any(word in name for word in chosen):
                continue
            print(name, flush=True)
            speeds: dict[str, list[float]] = {"old": [], "new": []}
            for _ in range(args.pairs):
                for side in ("old", "new"):  # A B A B
                    if case == "startup":  # timed from here: the older bench.py may not have the case
                        result = startup_wall(store, src=trees[side] / "src")
                    else:
                        script = str(trees[side] / "benchmarks" / "bench.py")
                        result = run_case(case, script, store=store, **kwargs)
                    speeds[side].append(speed(result, kind))
            old, new = statistics.median(speeds["old"]), statistics.median(speeds["new"])
            shown = (lambda v: f"{v:.0f}") if kind == "rate" else (lambda v: f"{1 / v:.1f} s")
            rows.append((name, shown(old), shown(new), new / old))
    finally:
        for tree in trees.values():
            if tree != ROOT:
                subprocess.run(
                    ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False
                )
    lines = [
        f"# {args.new or 'working tree'} against {args.old}",
        "",
        f"Machine: {cpu_name()}, medians of {args.pairs} A B A B pairs, each run in a fresh process.",
        "",
        "| case | old | new | new/old |",
        "|:--|--:|--:|--:|",
        *(f"| {n} | {o} | {w} | {r:.3f} |" for n, o, w, r in rows),
        "",
    ]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
