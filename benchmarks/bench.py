"""dqnrepro against Stable-Baselines3's DQN on this machine, side by side, as ratios.

    make bench                       # or: python benchmarks/bench.py [--quick] [--out benchmarks/results]
    python benchmarks/bench.py --cases tracking,startup    # some rows only -> bench_tracking_startup.md

Every measurement runs in a fresh subprocess (so its peak RSS is its own) and the two sides
alternate, A B A B, with the median reported: the machine is shared and noisy, so only ratios
measured in the same run mean anything. Cases:

- paper_k1: the seed paper's cadence (1 update per env step, batch 128, MLP 128x128, replay 1000,
  soft target tau 0.005 every step, AdamW 1e-4 amsgrad, gamma 0.95), env steps/s of one agent;
- paper_k10: the same for 10 seeds, dqnrepro as one process (K = 10) against SB3 run seed after seed,
  aggregate agent-steps/s; and the same with ``precision=bf16`` (the learner's products in bfloat16,
  opt-in; what it costs in learning: benchmarks/precision.py), on a CPU with bfloat16 matrix
  instructions only (elsewhere bf16 is emulated: the row says so);
- tracking: dqnrepro paper_k1 with MLflow logging on against logging.mlflow=false;
- startup: the whole process of a 200-env-step CartPole job (`python -m dqnrepro.train
  +experiment=cartpole_paper budget.env_steps=200`, greedy evaluation of 10 episodes) with MLflow on,
  into a store that exists (a sweep's second trial onwards); the peer is the same job with
  logging.mlflow=false. The first job into a new SQLite store also pays MLflow's table creation,
  reported beside it;
- tuned: cartpole_tuned for seeds 0-9 against SB3 with RL Baselines3 Zoo's CartPole-v1 settings on the
  same seeds, wall time to finish all ten and seeds whose greedy eval reaches 475. Both sides get the
  whole machine: dqnrepro as two multirun-style processes of five agents, SB3 as two worker processes
  of five seeds;
- atari: Pong with Nature DQN's preprocessing and network against SB3's DQN on the same settings
  (benchmarks/atari.py's sides, without its bf16 side): agent steps/s of the learning phase.

SB3 cannot clip gradients by value, so its side clips the norm at 10 where the paper clips values at
5; everything else is the same setting.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from measure import ROOT, cpu_name, peak_rss_mib, run_case  # benchmarks/: this script's folder

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
SOLVED = 475.0

# The seed paper's cadence, for both sides.
PAPER = dict(lr=1e-4, weight_decay=0.01, gamma=0.95, buffer=1000, batch=128, starts=128, tau=0.005)


def zoo_settings() -> dict:
    """RL Baselines3 Zoo's CartPole-v1 settings (hyperparams/dqn.yml), as `make zoo` runs them; read
    when a case needs them (importing the analysis here would bind dqnrepro before a measured side
    puts its own src/ first)."""
    sys.path.insert(0, str(ROOT))
    from analysis.zoo import RL_ZOO

    return RL_ZOO["dqn"]["CartPole-v1"]


def bf16_matrix_units() -> bool:
    """Whether this CPU multiplies bfloat16 matrices in hardware (AVX512-BF16 or AMX); without them
    torch emulates bf16 products, far slower than fp32 ones."""
    flags = Path("/proc/cpuinfo").read_text().split() if Path("/proc/cpuinfo").exists() else []
    return "avx512_bf16" in flags or "amx_bf16" in flags


# ---------------------------------------------------------------- the measured sides (in a subprocess)
def dqnrepro_paper(
    steps: int, num_seeds: int, mlflow: bool, store: str, device: str = "cpu", precision: str = "fp32"
) -> dict:
    sys.path.insert(0, str(ROOT / "src"))
    from hydra import compose, initialize_config_dir

    from dqnrepro.config_files import CONF_DIR
    from dqnrepro.train import run_training

    overrides = [
        "+experiment=cartpole_paper",
        f"budget.env_steps={steps}",
        "budget.episodes=null",
        f"num_seeds={num_seeds}",
        "eval.episodes=1",
        f"device={device}",
        f"precision={precision}",
        "logging.progress=false",
        f"logging.mlflow={str(mlflow).lower()}",
        f"tracking_uri={store}",
        f"output_dir={tempfile.mkdtemp(prefix='bench-out-')}",
    ]
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        cfg = compose("train", overrides=overrides)
    result = run_training(cfg, overrides)
    return {"wall_s": result.wall_time_s, "agent_steps": steps * num_seeds}


def sb3_paper_model(seed: int, total_steps: int, device: str = "cpu"):
    import torch
    from stable_baselines3 import DQN

    return DQN(
        "MlpPolicy",
        "CartPole-v1",
        learning_rate=PAPER["lr"],
        buffer_size=PAPER["buffer"],
        learning_starts=PAPER["starts"],
        batch_size=PAPER["batch"],
        tau=PAPER["tau"],
        gamma=PAPER["gamma"],
        train_freq=1,
        gradient_steps=1,
        target_update_interval=1,
        exploration_initial_eps=0.9,
        exploration_final_eps=0.1,
        exploration_fraction=min(1.0, 50 / total_steps),  # ~0.1 after 50 steps, as the paper's decay
        max_grad_norm=10.0,
        policy_kwargs=dict(
            net_arch=[128, 128],
            optimizer_class=torch.optim.AdamW,
            optimizer_kwargs=dict(amsgrad=True, weight_decay=PAPER["weight_decay"]),
        ),
        seed=seed,
        device=device,
        verbose=0,
    )


def sb3_paper(steps: int, num_seeds: int, device: str = "cpu") -> dict:
    import torch

    torch.set_num_threads(1)
    wall = 0.0
    for seed in range(num_seeds):
        model = sb3_paper_model(seed, steps, device)
        start = time.perf_counter()
        model.learn(total_timesteps=steps)
        wall += time.perf_counter() - start
    return {"wall_s": wall, "agent_steps": steps * num_seeds}


def _sb3_zoo_seed(seed: int, steps: int) -> float:
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    params = {k: v for k, v in zoo_settings().items() if k != "n_timesteps"}
    model = DQN("MlpPolicy", "CartPole-v1", seed=seed, device="cpu", verbose=0, **params)
    model.learn(total_timesteps=steps)
    env = gym.make("CartPole-v1")
    returns = []
    for episode in range(10):
        obs, _ = env.reset(seed=10_000 + seed * 100 + episode)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(int(action))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))


def sb3_zoo(seeds: int, steps: int) -> dict:
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        evals = list(pool.map(_sb3_zoo_seed, range(seeds), [steps] * seeds))
    return {"wall_s": time.perf_counter() - start, "evals": evals, "solved": sum(e >= SOLVED for e in evals)}


def dqnrepro_tuned(seeds: int, steps: int, store: str) -> dict:
    """cartpole_tuned on seeds 0..seeds-1: two processes of seeds/2 agents, as `-m ... seed=0,5` runs;
    ``steps`` 0 keeps the preset's own budget."""
    half = seeds // 2
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_TRACKING_URI": store}
    out = Path(tempfile.mkdtemp(prefix="bench-tuned-"))
    start = time.perf_counter()
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "dqnrepro.train",
                "+experiment=cartpole_tuned",
                *([f"budget.env_steps={steps}"] if steps else []),
                f"num_seeds={half}",
                f"seed={first}",
                "logging.progress=false",
                f"hydra.run.dir={out / str(first)}",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for first in (0, half)
    ]
    logs = [p.communicate()[0] for p in procs]
    wall = time.perf_counter() - start
    if any(p.returncode for p in procs):
        raise RuntimeError("cartpole_tuned failed:\n" + "\n".join(log[-2000:] for log in logs))
    evals = [float(m) for log in logs for m in re.findall(r"seed \d+: final eval ([0-9.]+)", log)]
    return {"wall_s": wall, "evals": evals, "solved": sum(e >= SOLVED for e in evals)}


STARTUP_STEPS = 200


def startup_wall(store: str, mlflow: bool = True, src: Path = ROOT / "src") -> dict:
    """Wall seconds of one whole ``python -m dqnrepro.train`` process of a 200-env-step CartPole job
    (the code under ``src``, so that revisions.py can time an older checkout)."""
    out = Path(tempfile.mkdtemp(prefix="bench-startup-"))
    args = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        "+experiment=cartpole_paper",
        f"budget.env_steps={STARTUP_STEPS}",
        "budget.episodes=null",
        "logging.progress=false",
        f"logging.mlflow={str(mlflow).lower()}",
        f"tracking_uri={store}",
        f"hydra.run.dir={out}",
    ]
    env = {**os.environ, "PYTHONPATH": str(src)}
    env.pop("MLFLOW_TRACKING_URI", None)
    start = time.perf_counter()
    done = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"start-up job failed:\n{done.stderr[-3000:]}")
    return {"wall_s": wall, "agent_steps": STARTUP_STEPS}


CASES = {
    "dqnrepro_paper": lambda a: dqnrepro_paper(a.steps, a.seeds, a.mlflow, a.store, a.device, a.precision),
    "sb3_paper": lambda a: sb3_paper(a.steps, a.seeds, a.device),
    "dqnrepro_tuned": lambda a: dqnrepro_tuned(a.seeds, a.steps, a.store),
    "sb3_zoo": lambda a: sb3_zoo(a.seeds, a.steps),
}


# ---------------------------------------------------------------- the comparison
@dataclass
class Plan:
    """What every row of one table is measured with."""

    quick: bool
    reps: int  # A B A B pairs
    k1_steps: int
    k10_steps: int
    sb3_k10_steps: int
    store: str  # the SQLite store every MLflow-on case logs into

    @classmethod
    def of(cls, quick: bool) -> Plan:
        k1_steps, k10_steps, sb3_k10_steps = (2_000, 1_000, 500) if quick else (20_000, 20_000, 5_000)
        store_dir = Path(tempfile.mkdtemp(prefix="bench-store-"))
        store = f"sqlite:///{store_dir / 'mlflow.db'}"
        return cls(quick, 1 if quick else 2, k1_steps, k10_steps, sb3_k10_steps, store)


def pair(plan: Plan, name: str, a: tuple[str, dict], b: tuple[str, dict], target: float) -> dict:
    """Two cases' speeds, A B A B, as a row: the medians and their ratio against ``target``."""
    ra, rb = [], []
    for _ in range(plan.reps):  # A B A B
        ra.append(run_case(a[0], **a[1]))
        rb.append(run_case(b[0], **b[1]))
    speed_a = statistics.median(r["agent_steps"] / r["wall_s"] for r in ra)
    speed_b = statistics.median(r["agent_steps"] / r["wall_s"] for r in rb)
    return {
        "case": name,
        "dqnrepro": f"{speed_a:.0f}",
        "peer": f"{speed_b:.0f}",
        "ratio": speed_a / speed_b,
        "target": f">= {target:g}",
        "met": speed_a / speed_b >= target,
        "dqnrepro_peak_rss_mib": max(r["peak_rss_mib"] for r in ra),
        "peer_peak_rss_mib": max(r["peak_rss_mib"] for r in rb),
    }


def k1_row(plan: Plan) -> dict:
    print("paper cadence, one agent")
    return pair(
        plan,
        "paper cadence K=1: env steps/s (peer: SB3 DQN)",
        ("dqnrepro_paper", dict(steps=plan.k1_steps, seeds=1, store=plan.store)),
        ("sb3_paper", dict(steps=plan.k1_steps, seeds=1)),
        2.0,
    )


def k10_row(plan: Plan) -> dict:
    print("paper cadence, ten agents")
    return pair(
        plan,
        "paper cadence K=10 in one process: agent-steps/s (peer: SB3, 10 seeds one after another)",
        ("dqnrepro_paper", dict(steps=plan.k10_steps, seeds=10, store=plan.store)),
        ("sb3_paper", dict(steps=plan.sb3_k10_steps, seeds=10)),
        6.0,
    )


def bf16_row(plan: Plan) -> dict:
    if not bf16_matrix_units():
        return {
            "case": "paper cadence K=10 in one process, precision=bf16: not measured, this CPU has no "
            "bfloat16 matrix instructions (AVX512-BF16 or AMX), so bf16 is emulated and slower than fp32",
            "target": ">= 8",
            "met": False,
        }
    print("paper cadence, ten agents, precision=bf16")
    return pair(
        plan,
        "paper cadence K=10 in one process, precision=bf16: agent-steps/s (peer: SB3 fp32, as above)",
        ("dqnrepro_paper", dict(steps=plan.k10_steps, seeds=10, store=plan.store, precision="bf16")),
        ("sb3_paper", dict(steps=plan.sb3_k10_steps, seeds=10)),
        8.0,
    )


def tracking_row(plan: Plan) -> dict:
    print("tracking overhead")
    tracking = pair(
        plan,
        "MLflow logging on: env steps/s (peer: the same run with logging.mlflow=false)",
        ("dqnrepro_paper", dict(steps=plan.k1_steps, seeds=1, store=plan.store, mlflow=True)),
        ("dqnrepro_paper", dict(steps=plan.k1_steps, seeds=1, store=plan.store, mlflow=False)),
        0.95,
    )
    tracking["case"] += f"; overhead {100 * (1 / tracking['ratio'] - 1):.1f}% of wall time"
    return tracking


def startup_row(plan: Plan) -> dict:
    print("start-up: the whole process of a 200-env-step job")
    fresh = Path(tempfile.mkdtemp(prefix="bench-startup-store-"))
    first = startup_wall(f"sqlite:///{fresh / 'mlflow.db'}")["wall_s"]  # creates the store's tables
    on, off = [], []
    for _ in range(plan.reps + 1):  # A B A B
        on.append(startup_wall(plan.store)["wall_s"])
        off.append(startup_wall(plan.store, mlflow=False)["wall_s"])
    return {
        "case": f"start-up: whole process of a {STARTUP_STEPS}-env-step CartPole job, MLflow on, s "
        f"(peer: logging.mlflow=false); the first job into a new store {first:.1f} s",
        "dqnrepro": f"{statistics.median(on):.2f}",
        "peer": f"{statistics.median(off):.2f}",
        "ratio": statistics.median(off) / statistics.median(on),
        "target": "<= 4 s",
        "met": statistics.median(on) <= 4.0,
        "dqnrepro_peak_rss_mib": "",
        "peer_peak_rss_mib": "",
    }


def tuned_row(plan: Plan) -> dict:
    print("cartpole_tuned vs RL Zoo settings (once each: minutes)")
    # Each side at its own budget: the preset's (steps=0) and the Zoo's 50k env steps per seed.
    seeds = 2 if plan.quick else 10
    tuned = run_case("dqnrepro_tuned", seeds=seeds, steps=3_000 if plan.quick else 0, store=plan.store)
    zoo = run_case("sb3_zoo", seeds=seeds, steps=3_000 if plan.quick else zoo_settings()["n_timesteps"])
    ratio = zoo["wall_s"] / tuned["wall_s"]
    return {
        "case": f"cartpole_tuned, {seeds} seeds: wall s (solved) (peer: SB3 with the Zoo's settings)",
        "dqnrepro": f"{tuned['wall_s']:.1f} ({tuned['solved']}/{seeds})",
        "peer": f"{zoo['wall_s']:.1f} ({zoo['solved']}/{seeds})",
        "ratio": ratio,
        "target": f">= 8, {seeds}/{seeds} solved",
        "met": ratio >= 8 and tuned["solved"] == seeds,
        "dqnrepro_peak_rss_mib": tuned["peak_rss_mib"],
        "peer_peak_rss_mib": zoo["peak_rss_mib"],
    }


def atari_row(plan: Plan) -> dict:
    print("Atari: Pong, Nature DQN, the learning phase's agent steps/s")
    from atari import learning_rates  # its sides run benchmarks/atari.py in fresh processes

    starts, steps = (200, 400) if plan.quick else (1_000, 4_000)
    atari, _ = learning_rates(("dqnrepro", "sb3"), steps, starts, plan.reps)
    ours, peer = statistics.median(atari["dqnrepro"]), statistics.median(atari["sb3"])
    return {
        "case": f"Atari Pong, Nature DQN, update every 4: agent steps/s of {steps - starts} learning "
        f"steps after {starts} random (peer: SB3 DQN, same settings)",
        "dqnrepro": f"{ours:.1f}",
        "peer": f"{peer:.1f}",
        "ratio": ours / peer,
        "target": ">= 1.5",
        "met": ours / peer >= 1.5,
        "dqnrepro_peak_rss_mib": "",
        "peer_peak_rss_mib": "",
    }


# the table's rows, in order (``--cases`` picks a subset: a subset's table is bench_<cases>.md)
ROWS = {
    "k1": k1_row,
    "k10": k10_row,
    "bf16": bf16_row,
    "tracking": tracking_row,
    "startup": startup_row,
    "tuned": tuned_row,
    "atari": atari_row,
}
TABLE_CASES = tuple(ROWS)


def arguments() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--case", choices=sorted(CASES))
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--mlflow", type=lambda s: s == "True", default=True)
    parser.add_argument("--store", default="")
    parser.add_argument("--device", default="cpu", help="cpu, or cuda (benchmarks/gpu.py)")
    parser.add_argument("--precision", default="fp32", help="fp32 or bf16 (the learner's products)")
    parser.add_argument("--quick", action="store_true", help="short runs, one repetition: checks the script")
    parser.add_argument(
        "--cases",
        default=",".join(TABLE_CASES),
        help=f"comma-separated subset of the table's cases, in its order ({','.join(TABLE_CASES)})",
    )
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    return parser


def main() -> None:
    parser = arguments()
    args = parser.parse_args()
    if args.case:  # inside the subprocess
        result = CASES[args.case](args)
        print(json.dumps({**result, "peak_rss_mib": peak_rss_mib()}))
        return

    wanted = [c for c in args.cases.split(",") if c]
    if unknown := sorted(set(wanted) - set(TABLE_CASES)):
        parser.error(f"--cases: unknown {', '.join(unknown)}; choose from {','.join(TABLE_CASES)}")
    partial = wanted if wanted != list(TABLE_CASES) else []  # a subset is written beside the table
    plan = Plan.of(args.quick)
    rows = [row(plan) for case, row in ROWS.items() if case in wanted]
    write(rows, args.out, "bench_quick" if args.quick else "bench" + "".join(f"_{c}" for c in partial))


def write(rows: list[dict], out: Path, stem: str) -> None:
    import pandas as pd
    import torch

    out.mkdir(parents=True, exist_ok=True)
    columns = ["case", "dqnrepro", "peer", "ratio", "target", "met"]
    columns += ["dqnrepro_peak_rss_mib", "peer_peak_rss_mib"]
    df = pd.DataFrame(rows, columns=columns).astype(object).fillna("")  # a row may leave cells empty
    machine = (
        f"{cpu_name()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"torch {torch.__version__} (threads 1), {datetime.now(timezone.utc):%Y-%m-%d %H:%M UTC}"
    )
    df.to_csv(out / f"{stem}.csv", index=False)
    text = f"# Benchmark\n\nMachine: {machine}\n\n{df.to_markdown(index=False, floatfmt='.2f')}\n"
    (out / f"{stem}.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
