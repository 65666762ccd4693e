"""``dqnrepro-evaluate``: play a trained agent's greedy policy, say how it scores, optionally record it.

What it plays (SOURCE) is found by ``agent_lookup``: ``last`` (the newest trained job under ``outputs/``
or ``multirun/``), a job's, multirun's or agent's folder, a policy file or an agent's checkpoint, an
MLflow run id or a model URI ``models:/<model_id>`` in the store ``--store`` names (else
``MLFLOW_TRACKING_URI``, else ``./mlflow.db``); nothing is written to that store unless ``--log``.

Episode i is played on env seed ``seed + i``; the seeds are printed, and ``--seed`` repeats them. The
result is the mean and std of the returns and whether the mean reaches the env's solved score. With
``--log`` the evaluation is a new run (in the trained run's experiment when the store has it), tagged
with the run and model it evaluated; the trained run, FINISHED, is never changed.

    main(argv)                  the command: its arguments checked, each agent played, reported, logged
    parser(), check_arguments(args)   its arguments, each one refused by name before anything is loaded
    play(agent, args, seeds, video_dir)   an agent's episodes on the given env seeds (``Evaluation``)
    report(ev, epsilon)         what is printed of one agent's evaluation
    log_evaluation(ev, args, uri)   the evaluation as a new MLflow run; returns its id
"""

from __future__ import annotations

import argparse
import math
import os
import re
import secrets
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from dqnrepro.agent_lookup import Agent, agents_of, store_uri

MAX_EPISODES = 100_000


@dataclass
class Evaluation:
    agent: Agent
    seeds: list[int]
    returns: list[float]
    lengths: list[int]
    solved_score: float
    video: Path | None = None

    @property
    def mean(self) -> float:
        return sum(self.returns) / len(self.returns)

    @property
    def std(self) -> float:
        return math.sqrt(sum((r - self.mean) ** 2 for r in self.returns) / len(self.returns))

    @property
    def solved(self) -> bool:
        return self.mean >= self.solved_score


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dqnrepro-evaluate",
        description="Play a trained agent's greedy policy for N episodes: its mean, std and solved, "
        "optionally a video and an MLflow run of the evaluation.",
        epilog="examples:\n"
        "  dqnrepro-evaluate last --episodes 10 --video\n"
        "  dqnrepro-evaluate outputs/cartpole/2026-12-22_06-39-45 --episodes 10 --video\n"
        "  dqnrepro-evaluate outputs/cartpole/2026-12-22_06-39-45/seed0/policy.pt --seed 7\n"
        "  dqnrepro-evaluate 5a78817ce47d4a80b2f3ce8614341221 --store sqlite:///mlflow.db --log",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "source",
        help="last (the newest trained job under outputs/ or multirun/), a job or agent folder, a policy.pt "
        "or checkpoint.pt, a run id or models:/<id>",
    )
    p.add_argument("--episodes", type=int, default=10, help="episodes per agent (default 10)")
    p.add_argument(
        "--max-episode-steps",
        type=int,
        default=EPISODE_STEP_CAP,
        help=f"an episode is cut after this many steps, whatever its env's limit ({EPISODE_STEP_CAP:,})",
    )
    p.add_argument("--seed", type=int, default=None, help="env seed of the first episode (default: drawn)")
    p.add_argument("--epsilon", type=float, default=0.0, help="random actions' share (default 0: greedy)")
    p.add_argument("--agent", type=int, default=None, help="of a job's agents, only the one of this seed")
    p.add_argument(
        "--best", action="store_true", help="the policy of the best periodic evaluation (eval.keep_best)"
    )
    p.add_argument("--video", action="store_true", help="record the first episode of each agent as a GIF")
    p.add_argument("--video-max-frames", type=int, default=3000, help="frames at most per video")
    p.add_argument("--out", type=Path, default=None, help="where videos go (default ./evaluations/<time>)")
    p.add_argument("--store", default=None, help="the MLflow store of a run id, and of --log")
    p.add_argument("--log", action="store_true", help="log the evaluation as a new MLflow run")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    return p


def check_arguments(args: argparse.Namespace) -> None:
    """Every argument refused before anything is loaded or written, by name."""
    from dqnrepro.config import ConfigError

    if not 1 <= args.episodes <= MAX_EPISODES:
        raise ConfigError(f"--episodes ({args.episodes}) must be in [1, {MAX_EPISODES}]")
    if not 1 <= args.max_episode_steps <= 10 * EPISODE_STEP_CAP:
        most = 10 * EPISODE_STEP_CAP
        raise ConfigError(f"--max-episode-steps ({args.max_episode_steps}) must be in [1, {most:,}]")
    if args.seed is not None and not 0 <= args.seed < 2**31 - MAX_EPISODES:
        raise ConfigError(f"--seed ({args.seed}) must be in [0, {2**31 - MAX_EPISODES})")
    if not 0.0 <= args.epsilon <= 1.0:
        raise ConfigError(f"--epsilon ({args.epsilon}) must be in [0, 1]")
    if not 1 <= args.video_max_frames <= 100_000:
        raise ConfigError(f"--video-max-frames ({args.video_max_frames}) must be in [1, 100000]")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out ({str(args.out)!r}) is a file; give a folder")


# --- playing
EPISODE_STEP_CAP = 100_000  # steps: Atari's 27,000 (108,000 frames), CartPole's 500, with room to spare


def play(agent: Agent, args: argparse.Namespace, seeds: list[int], video_dir: Path | None) -> Evaluation:
    """``len(seeds)`` episodes of the agent's policy, episode i on env seed ``seeds[i]``."""
    import numpy as np

    from dqnrepro.config import check_device
    from dqnrepro.console import say
    from dqnrepro.policy import PolicyError, rebuild
    from dqnrepro.video import as_frame, write_gif

    try:
        policy = rebuild(agent.spec, agent.online, check_device(args.device))
    except PolicyError as err:  # which agent's file it was
        raise PolicyError(f"{agent.label}: {err}") from None
    env = policy.env.make("rgb_array" if video_dir is not None else None)
    rng = np.random.default_rng(seeds[0])
    returns: list[float] = []
    lengths: list[int] = []
    frames: list[np.ndarray] = []
    try:
        n_actions = int(env.action_space.n)  # type: ignore[attr-defined]
        for i, seed in enumerate(seeds):
            obs, _ = env.reset(seed=seed)
            record = video_dir is not None and i == 0
            total, steps, done = 0.0, 0, False
            while not done and steps < args.max_episode_steps:  # a spec's own limit may be 10**12
                if record and len(frames) < args.video_max_frames:
                    frames.append(as_frame(env.render(), 480))  # type: ignore[arg-type]
                action = policy.act(obs) if rng.random() >= args.epsilon else int(rng.integers(n_actions))
                obs, reward, terminated, truncated, _ = env.step(action)
                total, steps, done = total + float(reward), steps + 1, bool(terminated or truncated)
            returns.append(total)
            lengths.append(steps)
            if not done:
                say(
                    f"dqnrepro-evaluate: {agent.label}: episode seed {seed} cut at {steps:,} steps "
                    "(--max-episode-steps); its return is of those steps",
                    error=True,
                )
        fps = policy.env.video_fps(env)
    finally:
        env.close()
    video = None
    if video_dir is not None and frames:
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", agent.label).strip("_") or "agent"
        video = write_gif(frames, video_dir / f"{name}.gif", fps, 480)
    return Evaluation(agent, seeds, returns, lengths, policy.solved_score, video)


def report(ev: Evaluation, epsilon: float) -> str:
    spec = ev.agent.spec
    env_id = spec["env"].get("id")
    rule = "greedy" if epsilon == 0 else f"epsilon {epsilon:g}"
    verdict = "SOLVED" if ev.solved else "not solved"
    lines = [f"{ev.agent.label}: {env_id}, {spec['learner'].get('_target_', '?').rsplit('.', 1)[-1]}"]
    for seed, ret, length in zip(ev.seeds, ev.returns, ev.lengths, strict=True):
        lines.append(f"  episode seed {seed}: return {ret:.1f} ({length} steps)")
    lines.append(
        f"  {rule} mean {ev.mean:.1f} +- {ev.std:.1f} over {len(ev.returns)} episodes: {verdict} "
        f"(threshold {ev.solved_score:g})" + (f"; video {ev.video}" if ev.video else "")
    )
    return "\n".join(lines)


# --- logging the evaluation as a new run
def log_evaluation(ev: Evaluation, args: argparse.Namespace, uri: str) -> str:
    """A new run of the evaluation (the trained run's experiment when the store holds it); returns its id."""
    from mlflow.entities import Metric, Param
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    from dqnrepro.tracking.opening import check_local_store, check_mlflow_schema
    from dqnrepro.tracking.store import local_artifact_root
    from dqnrepro.tracking.tracker import EXPERIMENT_KIND, TRAINING_KIND

    check_local_store(uri)
    check_mlflow_schema(uri)
    client = MlflowClient(tracking_uri=uri)
    agent = ev.agent
    experiment_id, trained_name = None, agent.label
    if agent.run_id and agent.run_id_from_store:
        try:
            trained = client.get_run(agent.run_id)
            experiment_id, trained_name = trained.info.experiment_id, trained.info.run_name
        except MlflowException:
            experiment_id = None
    if experiment_id is None:
        name = f"{agent.spec.get('trained', {}).get('experiment') or 'dqnrepro'}-evaluations"
        found = client.get_experiment_by_name(name)
        experiment_id = (
            found.experiment_id
            if found
            else client.create_experiment(
                name, local_artifact_root(uri), tags={EXPERIMENT_KIND: TRAINING_KIND}
            )
        )
    tags = {"dqnrepro.kind": "evaluation", "source": str(args.source)}
    if agent.run_id:  # a file's own say-so is kept apart from a run the store vouches for
        tags["evaluated_run_id" if agent.run_id_from_store else "claimed_run_id"] = agent.run_id
    tags.update({"evaluated_model_id": agent.model_id} if agent.model_id else {})
    run = client.create_run(experiment_id, run_name=f"evaluate/{trained_name}", tags=tags)
    now = int(datetime.now().timestamp() * 1000)
    metrics = [Metric("eval/return", r, now, i) for i, r in enumerate(ev.returns)]
    metrics += [
        Metric("eval/return_mean", ev.mean, now, 0),
        Metric("eval/return_std", ev.std, now, 0),
        Metric("eval/solved", float(ev.solved), now, 0),
    ]
    params = {
        "episodes": len(ev.returns),
        "first_seed": ev.seeds[0],
        "epsilon": args.epsilon,
        "env_id": agent.spec["env"].get("id"),
    }
    client.log_batch(run.info.run_id, metrics=metrics, params=[Param(k, str(v)) for k, v in params.items()])
    if ev.video is not None:
        client.log_artifact(run.info.run_id, str(ev.video))
    client.set_terminated(run.info.run_id, "FINISHED")
    return str(run.info.run_id)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    from dqnrepro.config import ConfigError

    try:
        check_arguments(args)
        agents = agents_of(args.source, args.store, args.agent, args.best)
        first = args.seed if args.seed is not None else secrets.randbelow(2**31 - MAX_EPISODES)
        seeds = list(range(first, first + args.episodes))
        video_dir = None
        if args.video:
            video_dir = args.out or Path("evaluations") / datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
            video_dir.mkdir(parents=True, exist_ok=True)
        print(
            f"dqnrepro-evaluate: {len(agents)} agent(s), env seeds {seeds[0]}..{seeds[-1]} "
            f"(repeat with --seed {first})"
        )
        results = []
        for agent in agents:
            ev = play(agent, args, seeds, video_dir)
            print(report(ev, args.epsilon))
            if args.log:
                print(f"  logged as run {log_evaluation(ev, args, store_uri(args.store))}")
            results.append(ev)
    except ConfigError as err:
        print(f"dqnrepro-evaluate: {err}", file=sys.stderr)
        return 2
    if len(results) > 1:
        solved = sum(ev.solved for ev in results)
        means = [ev.mean for ev in results]
        print(f"{solved}/{len(results)} agents solved; their means {min(means):.1f} to {max(means):.1f}")
    return 0


if __name__ == "__main__":
    from dqnrepro.uris import credentials_to_environment  # a store's password off the command line

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)
    sys.exit(main())
