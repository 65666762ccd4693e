"""``dqnrepro-evaluate``: play a trained agent's greedy policy, say how it scores, optionally record it.

What it plays (SOURCE), in the order they are tried:

- ``last``: the newest trained job under ``outputs/`` or ``multirun/`` (``newest_job``);
- a job's folder (its ``seed<N>/`` agents, each evaluated), a multirun's folder (its jobs' agents), or
  one agent's ``seed<N>/`` folder;
- a policy file (``policy.pt``: weights and their spec, ``policy.py``) or an agent's ``checkpoint.pt``
  (its config and weights; a replay inside is mapped, not read);
- an MLflow run id (an agent's run: its logged model ``policy``, else its ``policy.pt`` artifact), or a
  model URI ``models:/<model_id>``, in the store ``--store`` names (else ``MLFLOW_TRACKING_URI``, else
  ``./mlflow.db``); nothing is written to that store unless ``--log``.

Episode i is played on env seed ``seed + i``; the seeds are printed, and ``--seed`` repeats them. The
result is the mean and std of the returns and whether the mean reaches the env's solved score. With
``--log`` the evaluation is a new run (in the trained run's experiment when the store has it), tagged
with the run and model it evaluated; the trained run, FINISHED, is never changed.

Everything loaded may come from anywhere: tensors and plain data only (``torch.load(weights_only=True)``,
no pickled code), and the config through the checks training applies (``policy.check_spec``).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import secrets
import sys
import tempfile
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

RUN_ID = re.compile(r"^[0-9a-f]{32}$")
MODEL_URI = re.compile(r"^models:/(m-[0-9a-f]{32})$")
MAX_EPISODES = 100_000


@dataclass
class Agent:
    """One trained agent to play: where it came from, its policy's spec and weights."""

    label: str
    spec: dict[str, Any]
    online: dict[str, Any]
    run_id: str | None = None
    model_id: str | None = None
    # where run_id comes from: the store itself (a run id or model URI given), or what a file says of
    # itself, which anyone can write: a file's claim is logged as a claim, never as the evaluated run
    run_id_from_store: bool = False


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


# --- finding what to play
def agents_of(source: str, store: str | None, only_seed: int | None, best: bool = False) -> list[Agent]:
    """The agents SOURCE names (see the module's docstring), refused by name if it names none; with
    ``best``, each one's policy of its best periodic evaluation."""
    from dqnrepro.config import ConfigError

    path = newest_job() if source == LAST else Path(source)
    if path.exists():
        agents = _agents_in_folder(path, best) if path.is_dir() else [_agent_of_file(path, path.parent.name)]
    elif RUN_ID.match(source) or MODEL_URI.match(source):
        agents = [_agent_of_run(source, store, best)]
    else:
        raise ConfigError(
            f"{source!r} is neither a file or folder here nor an MLflow run id (32 hex digits) or "
            "models:/<model_id>"
        )
    if only_seed is not None:
        agents = [a for a in agents if a.spec.get("trained", {}).get("seed") == only_seed]
        if not agents:
            raise ConfigError(f"--agent {only_seed}: no agent of seed {only_seed} in {source!r}")
    return agents


LAST = "last"
JOB_GLOBS = (
    "outputs/*/*/seed*/policy.pt",
    "multirun/*/*/*/seed*/policy.pt",
)  # Hydra's folders for runs, sweeps


def newest_job(root: Path | None = None) -> Path:
    """``last``: the job folder under ``outputs/`` or ``multirun/`` (of the folder the command runs in)
    whose agent finished most recently (its ``seed<N>/policy.pt``, written when an agent finishes): a
    refused or still-running job, which has none, is never picked."""
    from dqnrepro.config import ConfigError

    root = root or Path.cwd()
    policies = [p for pattern in JOB_GLOBS for p in root.glob(pattern) if p.is_file() and not p.is_symlink()]
    if not policies:
        raise ConfigError(
            f"last: no trained job under {root / 'outputs'} or {root / 'multirun'} (a job's "
            "seed<N>/policy.pt is written when its agent finishes); give the job's folder or a run id"
        )
    return max(policies, key=lambda p: p.stat().st_mtime).parent.parent


def _agents_in_folder(folder: Path, best: bool = False) -> list[Agent]:
    from dqnrepro.config import ConfigError
    from dqnrepro.policy import BEST_POLICY

    files = (BEST_POLICY,) if best else ("policy.pt", "checkpoint.pt")
    for name in files:  # one agent's folder
        if (folder / name).is_file() and re.fullmatch(r"seed\d+", folder.name):
            return [_agent_of_file(folder / name, folder.name)]
    agent_dirs = sorted(folder.glob("seed*/"), key=lambda p: _seed_number(p.name))
    if not agent_dirs:  # a multirun's folder: its jobs' agents
        agent_dirs = sorted(folder.glob("*/seed*/"), key=lambda p: (p.parent.name, _seed_number(p.name)))
    agents = []
    for agent_dir in agent_dirs:
        file = next((agent_dir / f for f in files if (agent_dir / f).is_file()), agent_dir / files[0])
        if file.is_file() and re.fullmatch(r"seed\d+", agent_dir.name):
            agents.append(_agent_of_file(file, str(agent_dir.relative_to(folder))))
    if not agents:
        what = f"{BEST_POLICY} (written by eval.keep_best=true)" if best else "policy.pt or checkpoint.pt"
        raise ConfigError(
            f"{str(folder)!r} holds no trained agent (a seed<N>/ folder with {what}, written when an agent "
            "finishes): give a job's folder, an agent's folder or file, or a run id"
        )
    return agents


def _seed_number(name: str) -> int:
    digits = name.removeprefix("seed")
    return int(digits) if digits.isdigit() else -1


def _agent_of_file(path: Path, label: str) -> Agent:
    """A policy file, or an agent's checkpoint (whose config gives the spec)."""
    import torch

    from dqnrepro.checkpoint import check_entries
    from dqnrepro.config import ConfigError
    from dqnrepro.policy import POLICY_KIND, read_policy

    try:
        check_entries(path)
        payload = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except ConfigError as err:
        raise ConfigError(f"{str(path)!r}: {str(err).split(': ', 1)[-1]}") from None
    except Exception as err:
        raise ConfigError(
            f"{str(path)!r} cannot be read as tensors and plain data ({type(err).__name__}: "
            f"{str(err)[:160]}): it is not a dqnrepro policy or checkpoint"
        ) from None
    if isinstance(payload, dict) and payload.get("kind") == POLICY_KIND:
        spec, online = read_policy(path)
        return Agent(_label(label, spec), spec, online, spec.get("trained", {}).get("run_id"))
    if isinstance(payload, dict) and payload.get("kind") == "population":
        raise ConfigError(
            f"{str(path)!r} is a population checkpoint (a job's whole state, to resume from): evaluate the "
            "job's folder or one of its seed<N>/ agents"
        )
    if isinstance(payload, dict) and payload and all(isinstance(v, torch.Tensor) for v in payload.values()):
        read_policy(path)  # bare weights: it says what to evaluate instead
    if not (isinstance(payload, dict) and isinstance(payload.get("config"), dict) and "online" in payload):
        raise ConfigError(f"{str(path)!r} is neither a dqnrepro policy nor an agent's checkpoint")
    online = {k: v.clone() for k, v in payload["online"].items()}  # off the mapped file
    spec = _spec_of_config(payload["config"], str(path), payload)
    return Agent(_label(label, spec), spec, online, payload.get("run_id"))


def _label(label: str, spec: dict[str, Any]) -> str:
    """An agent as its folder names it (``seed0``, ``3/seed1``), or, for a file moved out of its job, as
    its run is named (``cartpole/seed0``) from what the file says of itself."""
    if re.fullmatch(r"(.+/)?seed\d+", label):
        return label
    trained = spec.get("trained", {})
    if trained.get("seed") is not None:
        return f"{trained.get('experiment') or 'agent'}/seed{trained['seed']}"
    return label or "agent"


def _spec_of_config(config: dict, where: str, payload: dict) -> dict[str, Any]:
    """A policy's spec from the training config of an agent's checkpoint (spaces from its env)."""
    import gymnasium as gym
    from omegaconf import OmegaConf

    from dqnrepro.config import ConfigError, build, check_targets
    from dqnrepro.policy import ACTING_GROUPS, check_spec, policy_spec

    if not all(isinstance(config.get(g), dict) for g in ACTING_GROUPS):
        raise ConfigError(f"{where!r}: its config lacks the sections {', '.join(ACTING_GROUPS)}")
    check_targets({g: config[g] for g in ACTING_GROUPS})
    probe = build(OmegaConf.create({"env": config["env"]}), "env").make()
    try:
        space, actions = probe.observation_space, probe.action_space
        assert isinstance(space, gym.spaces.Box) and isinstance(actions, gym.spaces.Discrete)
        trained = {
            "seed": payload.get("seed"),
            "run_id": payload.get("run_id"),
            "env_steps": payload.get("env_step"),
        }
        spec = policy_spec(config, tuple(space.shape), space.dtype, int(actions.n), trained)
    finally:
        probe.close()
    check_spec(spec, where)
    return spec


def store_uri(store: str | None) -> str:
    import os

    from dqnrepro.tracking import resolve_tracking_uri

    if store:
        os.environ.pop("MLFLOW_TRACKING_URI", None)  # --store wins
    return resolve_tracking_uri(store, key="--store")


def _client(uri: str) -> Any:
    """A client of an existing store (a run id is looked up, never a store created)."""
    from mlflow.tracking import MlflowClient

    from dqnrepro.tracking.opening import check_existing_store

    check_existing_store(
        uri,
        "the store {shown!r} does not exist: give the store the run was logged to with --store (a run id "
        "is looked up, never a store created)",
    )
    return MlflowClient(tracking_uri=uri)


def _agent_of_run(source: str, store: str | None, best: bool = False) -> Agent:
    """An agent's run (its policy model, else its policy.pt artifact), or a model URI."""
    from mlflow.exceptions import MlflowException

    from dqnrepro.config import ConfigError
    from dqnrepro.policy import BEST_MODEL
    from dqnrepro.policy_model import MODEL_NAME, POLICY_FILE, policy_models
    from dqnrepro.uris import without_credentials

    uri = store_uri(store)
    client = _client(uri)
    shown = without_credentials(uri)
    try:
        if match := MODEL_URI.match(source):
            model_id = match.group(1)
            run_id = client.get_logged_model(model_id).source_run_id
        else:
            run_id = source
            models = policy_models(client, run_id, BEST_MODEL if best else MODEL_NAME)
            model_id = models[0].model_id if models else None
            if best and model_id is None:
                raise ConfigError(
                    f"run {run_id} has no model {BEST_MODEL} (it trained without eval.keep_best)"
                )
        with tempfile.TemporaryDirectory(prefix="dqnrepro-evaluate-") as tmp:
            if model_id is not None:
                import mlflow.artifacts

                location = client.get_logged_model(
                    model_id
                ).artifact_location  # this store's, not a registry's
                got = mlflow.artifacts.download_artifacts(  # from this store (a server's mlflow-artifacts:)
                    f"{location}/{POLICY_FILE}", dst_path=tmp, tracking_uri=uri
                )
                file = Path(got)
            else:
                file = Path(client.download_artifacts(run_id, POLICY_FILE, tmp))
            return _agent_of_downloaded(file, run_id, model_id)
    except MlflowException as err:
        raise ConfigError(
            f"{source}: not found in the store {shown!r} ({str(err).splitlines()[0][:160]}): give the store "
            "it was logged to with --store"
        ) from None


def _agent_of_downloaded(file: Path, run_id: str | None, model_id: str | None) -> Agent:
    from dqnrepro.policy import read_policy

    spec, online = read_policy(file)
    label = f"run {run_id}" + (f" (model {model_id})" if model_id else "")
    return Agent(label, spec, online, run_id, model_id, run_id_from_store=True)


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
