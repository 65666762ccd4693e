"""What precision=bf16 costs in learning: the `cartpole_corrected` preset on 20 seeds, fp32 against bf16.

    python benchmarks/precision.py [--seed 200] [--seeds 20] [--out benchmarks/results]
    python benchmarks/precision.py --analyse OUT_FP32 OUT_BF16     # only the table, from two job folders
    # the MinAtar proxy for the convolutional networks (Atari's bf16 cannot be checked on 20 seeds here):
    python benchmarks/precision.py --experiment minatar_dqn --seed 300 --seeds 20 --threshold 3 \
        --overrides budget.env_steps=20000 exploration.decay_steps=8000 exploration.warmup_steps=1000 \
        agent.learning_starts=1000 target_update.period=500 optimizer=adam optimizer.lr=1e-3 eval.episodes=20

Both sides train the same seeds, each as one process of K = 20 agents (MLflow off), the two processes
side by side (one core each). A job's folder holds `result.json` (each seed's final greedy evaluation,
10 episodes) and `seed<N>/episodes.csv`. Reported, each with a 95% percentile-bootstrap interval over
seeds: the final evaluation's IQM (it saturates at 500), and two measures that do not: the area under
the training curve (the mean return of the episode each env step belongs to, over the whole budget)
the best trailing 100-episode mean of training returns, and the env steps until that mean first
reaches 475 (seeds that never reach it counted at the budget, and said: with the preset's exploration
none does in 50k steps); P(bf16 > fp32) over seeds for each (ties 1/2, runs resampled).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from analysis.statistics import bootstrap_ci, iqm, probability_of_improvement  # noqa: E402

THRESHOLD, WINDOW = 475.0, 100


def train(
    precision: str,
    seed: int,
    seeds: int,
    out: Path,
    experiment: str = "cartpole_corrected",
    extra: tuple = (),
) -> subprocess.Popen:
    """One job of ``seeds`` agents in its own process; its folder gets result.json at the end."""
    overrides = [
        f"+experiment={experiment}",
        *extra,
        f"precision={precision}",
        f"seed={seed}",
        f"num_seeds={seeds}",
        "logging.mlflow=false",
        "logging.progress=false",
        "checkpoint.every_env_steps=null",
        f"output_dir={out}",
    ]
    code = (
        "import json, sys\n"
        "from hydra import compose, initialize_config_dir\n"
        "from dqnrepro.config_files import CONF_DIR\n"
        "from dqnrepro.train import run_training\n"
        f"overrides = {overrides!r}\n"
        "with initialize_config_dir(version_base='1.3', config_dir=str(CONF_DIR)):\n"
        "    cfg = compose('train', overrides=overrides)\n"
        "r = run_training(cfg, overrides)\n"
        "evals = {a.seed: a.final_eval_mean for a in r.agents}\n"
        f"open({str(out / 'result.json')!r}, 'w').write(json.dumps("
        "{'evals': evals, 'wall_s': r.wall_time_s, 'env_steps': r.env_steps}))\n"
    )
    return subprocess.Popen([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT / "src")})


def per_seed(folder: Path, threshold: float = THRESHOLD) -> pd.DataFrame:
    """One row per seed: final eval, area under the training curve, env steps to a 100-episode 475."""
    result = json.loads((folder / "result.json").read_text())
    budget = int(result["env_steps"])
    rows = []
    for seed, final in sorted(result["evals"].items(), key=lambda kv: int(kv[0])):
        episodes = pd.read_csv(folder / f"seed{seed}" / "episodes.csv")
        returns, lengths = episodes["return"].to_numpy(), episodes["length"].to_numpy()
        auc = float((returns * lengths).sum() / lengths.sum())  # each env step weighs its episode's return
        trailing = episodes["return"].rolling(WINDOW).mean().to_numpy()
        reached = np.flatnonzero(trailing >= threshold)
        steps = int(episodes["env_step"].iloc[reached[0]]) if reached.size else budget
        rows.append(
            {
                "seed": int(seed),
                "final": final,
                "auc": auc,
                "best100": float(np.nanmax(trailing)) if returns.size >= WINDOW else float("nan"),
                "steps": steps,
                "reached": bool(reached.size),
            }
        )
    return pd.DataFrame(rows)


def table(fp32: pd.DataFrame, bf16: pd.DataFrame, threshold: float = THRESHOLD) -> str:
    lines = [
        "| measure | fp32 [95% CI] | bf16 [95% CI] | P(bf16 > fp32) [95% CI] |",
        "|:--|--:|--:|--:|",
    ]
    measures = [
        ("final greedy eval, IQM", "final", iqm, 1),
        (f"final greedy eval, seeds >= {threshold:g}", "final", None, 1),
        ("area under the training curve, IQM", "auc", iqm, 1),
        ("best 100-episode training mean, IQM", "best100", iqm, 1),
        (f"env steps to a 100-episode mean of {threshold:g}, IQM (fewer is better)", "steps", iqm, -1),
    ]
    for label, column, statistic, sign in measures:
        x, y = bf16[column].to_numpy(float), fp32[column].to_numpy(float)
        if statistic is None:
            solved = [f"{int((v >= threshold).sum())}/{v.size}" for v in (y, x)]
            lines.append(f"| {label} | {solved[0]} | {solved[1]} | |")
            continue
        cells = []
        for values in (y, x):
            low, high = bootstrap_ci((values,), statistic)
            cells.append(f"{float(statistic(values)):.1f} [{float(low):.1f}, {float(high):.1f}]")
        p = float(probability_of_improvement(sign * x, sign * y))
        low, high = bootstrap_ci((sign * x, sign * y), probability_of_improvement)
        lines.append(f"| {label} | {cells[0]} | {cells[1]} | {p:.2f} [{float(low):.2f}, {float(high):.2f}] |")
    never = [f"{name} {int((~df['reached']).sum())}" for name, df in (("fp32", fp32), ("bf16", bf16))]
    lines.append("")
    lines.append(
        f"Seeds whose 100-episode mean never reached {threshold:g} (counted at the budget): "
        f"{', '.join(never)}."
    )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=200)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    parser.add_argument("--experiment", default="cartpole_corrected", help="the preset both sides train")
    parser.add_argument("--overrides", nargs="*", default=[], help="more overrides for both sides")
    parser.add_argument("--threshold", type=float, default=THRESHOLD, help="the score counted as solved")
    parser.add_argument("--analyse", nargs=2, type=Path, metavar=("FP32_DIR", "BF16_DIR"))
    args = parser.parse_args()
    if args.analyse:
        folders = args.analyse
    else:
        base = Path(tempfile.mkdtemp(prefix="precision-"))
        folders = [base / "fp32", base / "bf16"]
        jobs = [
            train(p, args.seed, args.seeds, f, args.experiment, tuple(args.overrides))
            for p, f in zip(("fp32", "bf16"), folders, strict=True)
        ]
        if any(job.wait() != 0 for job in jobs):
            sys.exit("a training job failed")
    fp32, bf16 = (per_seed(f, args.threshold) for f in folders)
    text = table(fp32, bf16, args.threshold)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    name = "precision.md" if args.experiment == "cartpole_corrected" else f"precision_{args.experiment}.md"
    (args.out / name).write_text(text + "\n")


if __name__ == "__main__":
    main()
