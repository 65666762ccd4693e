"""What each learner costs: env steps/s per agent of DQN, C51, QR-DQN, IQN, noisy DQN and Rainbow.

    make bench-learners          # or: python benchmarks/learners.py [--quick] [--out benchmarks/results]

Each measurement is a real training in a fresh subprocess (MLflow off), timed by the loop's own clock
over the whole job. The cases run in turn, then again (A B C ... A B C ...), and the median is reported,
with each learner's ratio to DQN on the same setting. Settings:

- cartpole_corrected K=1 and K=10: the ``cartpole_corrected`` preset (MLP 128x128, batch 128, an update per
  env step);
  Rainbow is the ``rainbow_cartpole`` preset (dueling, noisy, PER, 3-step, C51, Double);
  QR-DQN with 50 quantiles (SB3-contrib's default: the Atari paper's 200 build a 200 x 200 table per
  transition), IQN with its paper's 64 + 64 + 32 sampled fractions;
- minatar K=1: the ``minatar_dqn`` preset on Breakout (an update per frame, batch 32).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LEARNERS = {  # on top of the setting's preset
    "dqn": [],
    "c51": ["learner=c51", "learner.v_min=0", "learner.v_max=100"],
    "qr": ["learner=qr", "learner.num_quantiles=50"],
    "iqn": ["learner=iqn"],
    "noisy dqn": ["network.noisy=true", "exploration=none"],
}
RAINBOW = {  # the setting's Rainbow
    "cartpole_corrected": ["+experiment=rainbow_cartpole"],
    "minatar_dqn": [
        "+experiment=minatar_dqn",
        "learner=c51",
        "network.noisy=true",
        "network.dueling=true",
        "exploration=none",
        "replay=prioritized",
        "replay.n_step=3",
        "agent.double_dqn=true",
    ],
}
SETTINGS = {
    "cartpole_corrected K=1": ("cartpole_corrected", 1),
    "cartpole_corrected K=10": ("cartpole_corrected", 10),
    "minatar K=1": ("minatar_dqn", 1),
}
TRAIN = """
import json, sys
from hydra import compose, initialize_config_dir
from dqnrepro.config_files import CONF_DIR
from dqnrepro.train import run_training
overrides = json.loads(sys.argv[1])
with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
    cfg = compose("train", overrides=overrides)
result = run_training(cfg, overrides)
print(json.dumps({"wall_s": result.wall_time_s, "env_steps": result.env_steps}))
"""


def overrides_for(setting: str, learner: str, steps: int, starts: int, folder: str) -> list[str]:
    preset, k = SETTINGS[setting]
    chosen = RAINBOW[preset] if learner == "rainbow" else [f"+experiment={preset}", *LEARNERS[learner]]
    if preset == "minatar_dqn":  # C51's own support [-10, 10]: CartPole's [0, 100] is CartPole's
        chosen = [o for o in chosen if not o.startswith("learner.v_")]
    return [
        *chosen,
        f"num_seeds={k}",
        f"budget.env_steps={steps}",
        f"agent.learning_starts={starts}",
        "replay.capacity=20000",
        "eval.episodes=1",
        "checkpoint.every_env_steps=null",
        "logging.mlflow=false",
        "logging.progress=false",
        f"output_dir={folder}/out",
    ]


def measure(setting: str, learner: str, steps: int, starts: int) -> float:
    """Env steps/s per agent of a whole job (``starts`` steps of random play, then an update per step)."""
    with tempfile.TemporaryDirectory() as folder:
        overrides = overrides_for(setting, learner, steps, starts, folder)
        done = subprocess.run(
            [sys.executable, "-c", TRAIN, json.dumps(overrides)],
            capture_output=True, text=True, cwd=folder,
            env={**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_DISABLE_TELEMETRY": "true"},
        )  # fmt: skip
        if done.returncode != 0:
            raise RuntimeError(f"{overrides} failed:\n{done.stderr[-3000:]}")
        result = json.loads(done.stdout.strip().splitlines()[-1])
    return result["env_steps"] / result["wall_s"]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--reps", type=int, default=2)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    parser.add_argument("--settings", nargs="*", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--steps", type=int, help="env steps per job (default 6,000; --quick 1,500)")
    parser.add_argument("--starts", type=int, help="of which random play (default 1,000; --quick 500)")
    args = parser.parse_args()
    learners = [*LEARNERS, "rainbow"]
    results: dict[tuple[str, str], list[float]] = {}
    for _ in range(1 if args.quick else args.reps):
        for setting in args.settings:
            steps, starts = (1_500, 500) if args.quick else (6_000, 1_000)
            steps, starts = args.steps or steps, args.starts or starts
            for learner in learners:
                sps = measure(setting, learner, steps, starts)
                results.setdefault((setting, learner), []).append(sps)
                print(f"  {setting:14s} {learner:10s} {sps:8.0f} env steps/s per agent", flush=True)
    lines = [
        "# What each learner costs (`make bench-learners`)",
        "",
        f"Env steps/s per agent of a whole job ({starts:,} steps of random play, then an update per step,",
        f"{steps:,} in all; median of the repetitions, A B C ... A B C ...), and the ratio to DQN on the",
        "same setting.",
        "One torch thread, MLflow off, replay of 20k, evaluation of 1 episode included.",
        "",
        "| setting | " + " | ".join(learners) + " |",
        "|---|" + "---|" * len(learners),
    ]
    for setting in args.settings:
        base = statistics.median(results[(setting, "dqn")])
        cells = []
        for learner in learners:
            value = statistics.median(results[(setting, learner)])
            cells.append(f"{value:.0f} ({value / base:.2f}x)")
        lines.append(f"| {setting} | " + " | ".join(cells) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    name = "learners_quick.md" if args.quick else f"learners_{'_'.join(args.settings)}.md".replace(" ", "")
    (args.out / name).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
