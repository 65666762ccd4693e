"""What refilling costs: the same ten seeds x 3,000 env steps as two plain jobs of five seeds one after
the other (A) or as one job of ten seeds on five rows, ``population_size=5`` (B), pairs A B A B, MLflow
off, each preset named on the command line. Prints seconds of training (the jobs' own clocks) and B / A.

    .venv/bin/python benchmarks/refill_ab.py cartpole_corrected cartpole_tuned
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

STEPS = 3000


def training_seconds(preset: str, extra: list[str], out: Path) -> float:
    command = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        f"+experiment={preset}",
        f"budget.env_steps={STEPS}",
        "logging.mlflow=false",
        "logging.progress=false",
        "eval.episodes=1",
        f"output_dir={out}",
        *extra,
    ]
    if preset == "cartpole_tuned":  # its lr schedule spans the budget
        command.append(f"lr_schedule.total_iters={STEPS}")
    done = subprocess.run(command, capture_output=True, text=True, cwd=out.parent)
    found = re.search(r"env steps each, ([0-9.]+) s", done.stdout)
    if found is None:
        raise RuntimeError(done.stdout[-2000:] + done.stderr[-2000:])
    return float(found.group(1))


def main(presets: list[str]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for preset in presets:
            for pair in range(2):
                base = root / f"{preset}-{pair}"
                plain = sum(
                    training_seconds(preset, ["num_seeds=5", f"seed={seed}"], Path(f"{base}-plain{seed}"))
                    for seed in (0, 5)
                )
                refill = training_seconds(
                    preset, ["num_seeds=10", "population_size=5", "seed=0"], Path(f"{base}-refill")
                )
                print(
                    f"{preset} pair {pair}: two jobs of five seeds {plain:.1f} s, ten seeds on five rows "
                    f"{refill:.1f} s: x{refill / plain:.3f}",
                    flush=True,
                )


if __name__ == "__main__":
    main(sys.argv[1:] or ["cartpole_corrected", "cartpole_tuned"])
