"""Replay sampling on its own: microseconds per ``sample(batch)`` call, this tree against another.

    python benchmarks/replay.py [--old-src /path/to/other/checkout/src] [--pairs 3]

CartPole-shaped transitions (4 floats) in a full 10,000-slot ring with episode ends at 5% and time-limit
cuts at 1% of steps, uniform replay, batch 128; K = 1 and K = 10; one-step and 3-step transitions. Each
measurement runs in a fresh process (``--case``), the two trees alternating A B A B; the best of five
repeats of 2,000 calls per process, the median over the pairs reported, with old/new (> 1: this tree is
faster). Without ``--old-src`` only this tree is measured.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHAPES = [(1, 1), (10, 1), (1, 3), (10, 3)]  # (K, n_step)
BATCH, CAPACITY = 128, 10_000


def measure(num_agents: int, n_step: int) -> float:
    """Microseconds per sample() call of the dqnrepro on sys.path."""
    import numpy as np
    import torch

    from dqnrepro.replay import UniformReplay

    torch.set_num_threads(1)
    generators = [np.random.default_rng(seed) for seed in range(num_agents)]
    replay = UniformReplay(CAPACITY, num_agents, (4,), sample_generators=generators, n_step=n_step)
    data = np.random.default_rng(0)
    for _ in range(CAPACITY):
        obs = data.random((num_agents, 4), dtype=np.float32)
        terminated, truncated = data.random(num_agents) < 0.05, data.random(num_agents) < 0.01
        replay.add(obs, data.integers(0, 2, num_agents), data.random(num_agents), obs, terminated, truncated)
    calls = 2_000
    return min(timeit.repeat(lambda: replay.sample(BATCH), number=calls, repeat=5)) / calls * 1e6


def in_process(src: Path, num_agents: int, n_step: int) -> float:
    done = subprocess.run(
        [sys.executable, __file__, "--case", f"{num_agents},{n_step}", "--src", str(src)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(json.loads(done.stdout.strip().splitlines()[-1])["us"])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--old-src", type=Path, default=None, help="another checkout's src/ to compare with")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--case", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--src", type=Path, default=ROOT / "src", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.case:  # one measurement, in this fresh process
        sys.path.insert(0, str(args.src))
        num_agents, n_step = (int(v) for v in args.case.split(","))
        print(json.dumps({"us": measure(num_agents, n_step)}))
        return
    sides = {"new": ROOT / "src", **({"old": args.old_src} if args.old_src else {})}
    print(
        f"| K | n_step | {' | '.join(f'{side} (us per sample)' for side in sides)} |"
        + (" old/new |" if args.old_src else "")
    )
    print("|--:|--:|" + "--:|" * (len(sides) + bool(args.old_src)))
    for num_agents, n_step in SHAPES:
        times: dict[str, list[float]] = {side: [] for side in sides}
        for _ in range(args.pairs):
            for side in reversed(list(sides)):  # old first, then new: A B A B
                times[side].append(in_process(sides[side], num_agents, n_step))
        medians = {side: statistics.median(values) for side, values in times.items()}
        cells = " | ".join(f"{medians[side]:.1f}" for side in sides)
        ratio = f" {medians['old'] / medians['new']:.2f} |" if args.old_src else ""
        print(f"| {num_agents} | {n_step} | {cells} |{ratio}", flush=True)


if __name__ == "__main__":
    main()
