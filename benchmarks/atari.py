"""What Atari costs on this machine: dqnrepro's nature_dqn against Stable-Baselines3's DQN, side by side.

    make bench-atari        # or: python benchmarks/atari.py [--steps 4000] [--out benchmarks/results]

Both sides play Pong with Nature DQN's preprocessing (no-op starts, frame skip 4 with max-pooling,
84x84 grey, 4 stacked frames, life loss terminal, sign-clipped rewards), the Nature network, batch
32, one update every 4 agent steps, RMSProp, one torch thread, on the CPU. Each side runs twice in a
fresh process: once for the replay start alone (``--starts`` agent steps of random play, no updates)
and once for ``--steps`` agent steps; the difference is the learning phase, whose rate gives the cost
of one million emulator frames (250,000 agent steps). Sides alternate A B A B and the medians are
reported, with the replay memory per transition each side allocates. A third side is dqnrepro with
``precision=bf16`` (opt-in: the learner's convolutions and products in bfloat16; everything else fp32).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from measure import run_case  # noqa: E402  (the same fresh-process runner as make bench)

BUFFER = 20_000  # transitions on both sides (the replay's size does not change the step cost)


def dqnrepro_side(
    steps: int, starts: int, device: str = "cpu", seeds: int = 1, precision: str = "fp32"
) -> dict:
    from hydra import compose, initialize_config_dir

    from dqnrepro.config_files import CONF_DIR
    from dqnrepro.train import run_training

    overrides = [
        "+experiment=nature_dqn",
        f"num_seeds={seeds}",
        f"device={device}",
        f"precision={precision}",
        f"budget.env_steps={steps}",
        f"agent.learning_starts={starts}",
        f"replay.capacity={BUFFER}",
        "eval.episodes=0",
        "logging.progress=false",
        "logging.mlflow=false",
        f"output_dir={tempfile.mkdtemp(prefix='bench-atari-')}",
    ]
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        cfg = compose("train", overrides=overrides)
    result = run_training(cfg, overrides)
    import torch

    from dqnrepro.replay import UniformReplay

    replay = UniformReplay(10, 1, (4, 84, 84), torch.uint8, frame_stack=4)
    per_transition = sum(t[0, 0].numel() * t.element_size() for t in replay._fields().values())
    return {"wall_s": result.wall_time_s, "bytes_per_transition": per_transition}


def sb3_side(steps: int, starts: int, device: str = "cpu", seeds: int = 1) -> dict:
    import ale_py
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    torch.set_num_threads(1)
    gym.register_envs(ale_py)
    env = VecFrameStack(
        make_atari_env("ALE/Pong-v5", n_envs=1, seed=0, env_kwargs=dict(repeat_action_probability=0.0)),
        n_stack=4,
    )
    model = DQN(
        "CnnPolicy",
        env,
        learning_rate=2.5e-4,
        buffer_size=BUFFER,
        learning_starts=starts,
        batch_size=32,
        gamma=0.99,
        train_freq=4,
        gradient_steps=1,
        target_update_interval=10_000,
        exploration_fraction=1.0,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.1,
        optimize_memory_usage=False,
        policy_kwargs=dict(
            optimizer_class=torch.optim.RMSprop,
            optimizer_kwargs=dict(alpha=0.95, eps=0.01, centered=True),
        ),
        seed=0,
        device=device,
        verbose=0,
    )
    buffer = model.replay_buffer
    per_transition = (
        sum(
            a.nbytes
            for a in (
                buffer.observations,
                buffer.next_observations,
                buffer.actions,
                buffer.rewards,
                buffer.dones,
            )
        )
        // buffer.buffer_size
    )
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    return {"wall_s": time.perf_counter() - start, "bytes_per_transition": per_transition}


SIDES = {
    "dqnrepro": dqnrepro_side,
    # opt-in: the learner's convolutions and products in bfloat16 (AMX here); fp32 everything else
    "dqnrepro_bf16": functools.partial(dqnrepro_side, precision="bf16"),
    "sb3": sb3_side,
}


def learning_rates(
    sides: Iterable[str], steps: int, starts: int, reps: int
) -> tuple[dict[str, list[float]], dict[str, int]]:
    """Agent steps/s of each side's learning phase (a ``steps`` run less a ``starts``-only run, each
    in a fresh process), sides alternating A B A B; and each side's replay bytes per transition."""
    rates: dict[str, list[float]] = {side: [] for side in sides}
    memory: dict[str, int] = {}
    for _ in range(reps):
        for side in rates:
            short = run_case(side, __file__, steps=starts, starts=starts)
            long = run_case(side, __file__, steps=steps, starts=starts)
            rates[side].append((steps - starts) / max(long["wall_s"] - short["wall_s"], 1e-9))
            memory[side] = long["bytes_per_transition"]
    return rates, memory


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--case", choices=sorted(SIDES), help="one side, inside its own process")
    parser.add_argument("--steps", type=int, default=4_000, help="agent steps of the long run")
    parser.add_argument("--starts", type=int, default=1_000, help="agent steps of random play first")
    parser.add_argument("--reps", type=int, default=2)
    parser.add_argument("--device", default="cpu", help="cpu, or cuda (benchmarks/gpu.py)")
    parser.add_argument("--seeds", type=int, default=1, help="dqnrepro's population size K")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args()
    if args.case:  # inside the subprocess
        result = SIDES[args.case](args.steps, args.starts, args.device, args.seeds)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(json.dumps({**result, "peak_rss_mib": rss}))
        return

    learn_steps = args.steps - args.starts
    rates, memory = learning_rates(SIDES, args.steps, args.starts, args.reps)
    ours, peer = statistics.median(rates["dqnrepro"]), statistics.median(rates["sb3"])
    minutes_per_million_frames = {s: 250_000 / statistics.median(r) / 60 for s, r in rates.items()}
    lines = [
        f"# Atari cost ({datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {os.cpu_count()} cores, "
        "1 torch thread, CPU)",
        "",
        f"Pong, Nature preprocessing and network, an update every 4 agent steps; learning phase of "
        f"{learn_steps} agent steps after {args.starts} of random play; medians of {args.reps}.",
        "",
        "| side | agent steps/s (learning) | minutes per 1M frames | replay bytes per transition |",
        "|---|---:|---:|---:|",
    ]
    for side in SIDES:
        r = statistics.median(rates[side])
        lines.append(f"| {side} | {r:.1f} | {minutes_per_million_frames[side]:.1f} | {memory[side]:,} |")
    bf16 = statistics.median(rates["dqnrepro_bf16"])
    lines += [
        "",
        f"ratio dqnrepro / SB3 (agent steps/s): {ours / peer:.2f}; "
        f"with precision=bf16 (opt-in, changes numerics): {bf16 / peer:.2f}",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "atari.md").write_text(text)


if __name__ == "__main__":
    main()
