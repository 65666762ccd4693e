"""Train a population of DQN agents, one MLflow run per agent.

    python -m dqnrepro.train +experiment=cartpole [group=option ...] [key=value ...]

The loop reads top to bottom in the order an agent lives it: act, step, store, learn, update the
target, log, finish. Every decision is a call to a component built from ``conf/``; the loop never
branches on a variant's name. All K agents step in lockstep (one env each); tensors carry a leading
agent axis.
"""

from __future__ import annotations

import copy
import json
import os
import random
import shutil
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import cast

import gymnasium as gym
import hydra
import numpy as np
import pandas as pd
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from dqnrepro import __version__
from dqnrepro.agent import DQNLearner
from dqnrepro.checkpoint import (
    POPULATION_CHECKPOINT,
    CheckpointError,
    agent_slice,
    config_differences,
    find_auto_checkpoint,
    read_population_checkpoint,
    save_checkpoint,
    write_population_metadata,
)
from dqnrepro.config import ConfigError, TopLevel, apply_command_line_choices, build, validate
from dqnrepro.envs import EnvSpec, env_state, final_observations, set_env_state
from dqnrepro.evaluation import Evaluator
from dqnrepro.exploration import ExplorationSchedule, epsilon_greedy
from dqnrepro.replay import ReplayMemory
from dqnrepro.reward_clip import RewardTransform
from dqnrepro.seeding import numpy_generators, stream_seed, torch_generators
from dqnrepro.summary import episode_summary, iqm
from dqnrepro.sweep import JobRecord, SweepContext
from dqnrepro.target_update import TargetUpdate
from dqnrepro.tracking import NullTracker, Tracker, flatten, git_state, resolve_tracking_uri

# Overrides that do not change what an agent learns; left out of the `variant` tag.
NON_VARIANT_KEYS = (
    "seed",
    "num_seeds",
    "study",
    "tracking_uri",
    "output_dir",
    "device",
    "torch_threads",
    "flush_denormal",
    "objective",
    "logging",
    "resume",
    "checkpoint",
)
# What a resumed run may change: where it runs and how it reports, never what it learns.
RESUME_MAY_DIFFER = (
    "study",
    "tracking_uri",
    "output_dir",
    "device",
    "torch_threads",
    "objective",
    "logging",
    "resume",
    "checkpoint",
    "hydra",
)


class TrainingInterrupted(Exception):
    """SIGTERM / SIGINT / SIGUSR2 arrived: a checkpoint was written and the runs marked KILLED."""

    def __init__(self, signal_name: str, checkpoint: Path) -> None:
        super().__init__(f"{signal_name}: stopped; resume with resume={checkpoint}")
        self.signal_name, self.checkpoint = signal_name, checkpoint


@dataclass
class AgentResult:
    seed: int
    run_id: str
    final_eval_mean: float
    final_eval_std: float
    summary: dict[str, float]
    checkpoint: Path
    episode_returns: np.ndarray


@dataclass
class TrainResult:
    experiment_name: str
    study: str
    variant: str
    tracking_uri: str
    experiment_id: str
    output_dir: Path
    wall_time_s: float
    env_steps: int  # per agent (the loop's steps)
    agents: list[AgentResult] = field(default_factory=list)  # the agents that finished their budget
    failed: dict[int, str] = field(default_factory=dict)  # seed -> reason, for agents that diverged
    objective_name: str = "iqm"

    @property
    def objective(self) -> float:
        """What a sweeper optimises: the IQM (or mean) over seeds of the final evaluation."""
        evals = np.array([a.final_eval_mean for a in self.agents])
        return float(evals.mean()) if self.objective_name == "mean" else iqm(evals)


def _result_state(result: AgentResult) -> dict:
    return {
        "seed": result.seed,
        "run_id": result.run_id,
        "final_eval_mean": result.final_eval_mean,
        "final_eval_std": result.final_eval_std,
        "summary": dict(result.summary),
        "checkpoint": str(result.checkpoint),
        "episode_returns": torch.from_numpy(np.asarray(result.episode_returns, dtype=np.float64)),
    }


def _result_from_state(state: dict) -> AgentResult:
    return AgentResult(
        int(state["seed"]),
        str(state["run_id"]),
        float(state["final_eval_mean"]),
        float(state["final_eval_std"]),
        {k: float(v) for k, v in state["summary"].items()},
        Path(state["checkpoint"]),
        state["episode_returns"].numpy(),
    )


def _tuples(value):
    """random.getstate() comes back from a checkpoint with its tuples intact, or as lists: make tuples."""
    return tuple(_tuples(v) for v in value) if isinstance(value, (list, tuple)) else value


def _check_writable(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise ConfigError(
            f"output_dir ({str(folder)!r}) is not writable ({err.strerror or err}): choose "
            "output_dir=<a folder you can write>"
        ) from None


def _load_resume(resume: str | None, resolved: dict, tracking_uri: str | None, name: str) -> dict | None:
    """The population checkpoint ``resume`` names (a path, an MLflow run id or ``auto``), checked against
    this config; None to start afresh."""
    if not resume:
        return None
    if resume == "auto":
        roots = [Path.cwd() / "outputs" / name, Path.cwd() / "multirun" / name]
        path = find_auto_checkpoint(roots, resolved, RESUME_MAY_DIFFER)
        if path is None:
            print(
                f"dqnrepro: resume=auto found no unfinished checkpoint of this config under {roots[0]} or "
                f"{roots[1]}; starting afresh",
                file=sys.stderr,
            )
            return None
    elif Path(resume).suffix == ".pt" or "/" in resume or Path(resume).exists():
        path = Path(resume).expanduser().resolve()
    else:  # an MLflow run id: its job's checkpoint is in the run's tags
        if tracking_uri is None:
            raise ConfigError(
                f"resume ({resume!r}) looks like a run id, but logging.mlflow=false; give a path"
            )
        from mlflow.tracking import MlflowClient

        try:
            tags = MlflowClient(tracking_uri).get_run(resume).data.tags
        except Exception as err:
            raise ConfigError(
                f"resume ({resume!r}) is neither a checkpoint file nor a run in {tracking_uri} "
                f"({str(err)[:120]}); give a checkpoint.pt path, a run id, or resume=auto"
            ) from None
        if "resume_checkpoint" not in tags:
            raise ConfigError(
                f"resume: run {resume} has no resume_checkpoint tag; give the checkpoint's path"
            )
        path = Path(tags["resume_checkpoint"])
    payload = read_population_checkpoint(path, __version__)
    meta = path.with_suffix(".json")
    if payload.get("finished") or (meta.is_file() and json.loads(meta.read_text()).get("finished")):
        raise CheckpointError(f"resume: the job of {str(path)!r} already finished; nothing to resume")
    differences = config_differences(payload["config"], resolved, RESUME_MAY_DIFFER)
    if differences:
        raise CheckpointError(
            f"resume: {str(path)!r} was written with a different config: "
            + "; ".join(differences[:20])
            + ". Resume with the checkpoint's settings (its config.yaml), or start afresh without resume"
        )
    payload["path"] = path
    return payload


def variant_of(overrides: list[str]) -> str:
    """The overrides that define what the agents learn (seed and bookkeeping left out), last one per key."""
    by_key = {}
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if key.split(".")[0] not in NON_VARIANT_KEYS:
            by_key[key] = o
    return " ".join(sorted(by_key.values())) or "default"


def _torch_dtype(np_dtype: np.dtype) -> torch.dtype:
    return torch.from_numpy(np.zeros(0, dtype=np_dtype)).dtype


@dataclass
class Components:
    """Everything the loop calls, built from the config groups before any run starts."""

    spec: EnvSpec
    envs: gym.vector.VectorEnv
    n_actions: int
    learner: DQNLearner
    replay: ReplayMemory
    exploration: ExplorationSchedule
    target_update: TargetUpdate
    reward_clip: RewardTransform
    explore_rngs: list[np.random.Generator]
    evaluator: Evaluator


def build_components(
    cfg: DictConfig, settings: TopLevel, seeds: list[int], device: torch.device
) -> Components:
    """Instantiate every group; runtime facts (spaces, K, device, RNG streams) passed as keyword arguments."""
    K, agent = len(seeds), settings.agent
    spec: EnvSpec = build(cfg, "env")
    envs = spec.make_vector(K)
    obs_space, action_space = envs.single_observation_space, envs.single_action_space
    assert isinstance(obs_space, gym.spaces.Box) and isinstance(action_space, gym.spaces.Discrete)
    obs_shape, n_actions = tuple(obs_space.shape), int(action_space.n)
    online = build(
        cfg,
        "network",
        obs_shape=obs_shape,
        n_actions=n_actions,
        num_agents=K,
        init_generators=torch_generators(seeds, "network"),
    ).to(device)
    loss = build(cfg, "loss")
    try:
        learner = DQNLearner(
            online,
            copy.deepcopy(online),
            build(cfg, "optimizer"),
            loss,
            agent.gamma,
            agent.double_dqn,
            agent.bootstrap_on_truncation,
            agent.grad_clip_value,
            agent.grad_clip_norm,
            build(cfg, "lr_schedule"),
        )
    except (ValueError, TypeError) as err:
        raise ConfigError(f"optimizer or lr_schedule: {err}") from None
    replay = build(
        cfg,
        "replay",
        num_agents=K,
        obs_shape=obs_shape,
        obs_dtype=_torch_dtype(obs_space.dtype),
        device=device,
        sample_generators=numpy_generators(seeds, "replay"),
        gamma=agent.gamma,
        frame_stack=spec.frame_stack,
    )
    evaluator = Evaluator(
        [spec.make() for _ in range(K)],
        [stream_seed(s, "eval") for s in seeds],
        numpy_generators(seeds, "eval"),
        obs_shape,
        obs_space.dtype,
        device,
    )
    return Components(
        spec,
        envs,
        n_actions,
        learner,
        replay,
        build(cfg, "exploration"),
        build(cfg, "target_update"),
        build(cfg, "reward_clip"),
        numpy_generators(seeds, "exploration"),
        evaluator,
    )


def _start_runs(
    tracker: Tracker,
    name: str,
    study: str,
    variant: str,
    seeds: list[int],
    overrides: list[str],
    resolved: dict,
    out: Path,
    extra_tags: dict[str, str],
) -> None:
    source = git_state()
    tags = [
        {
            "study": study,
            "variant": variant,
            "seed": str(s),
            "agent_index": str(k),
            "num_seeds": str(len(seeds)),
            "dqnrepro_version": __version__,
            "overrides": " ".join(overrides)[:5000],
            **source,
            **extra_tags,
        }
        for k, s in enumerate(seeds)
    ]
    tracker.start_runs([f"{name}/seed{s}" for s in seeds], tags, flatten(resolved))
    for k in range(len(seeds)):
        tracker.log_artifact(k, out / "config.yaml")
        tracker.log_artifact(k, out / "overrides.yaml")


def run_training(
    cfg: DictConfig,
    overrides: list[str] | None = None,
    output_dir: str | Path | None = None,
    sweep: SweepContext | None = None,
    job_num: int | None = None,
) -> TrainResult:
    """Validate, build every component, then train; MLflow runs start only once all of that worked.

    Inside a sweep, the runs join the sweep's study and nest under its parent run.
    """
    overrides = list(overrides or [])
    cfg = apply_command_line_choices(cfg, overrides)
    settings = validate(cfg)
    torch.set_num_threads(settings.torch_threads)
    torch.set_flush_denormal(settings.flush_denormal)
    device = torch.device(settings.device)
    K = settings.num_seeds
    seeds = [settings.seed + k for k in range(K)]
    agent_cfg, budget, log_cfg, eval_cfg = settings.agent, settings.budget, settings.logging, settings.eval
    c = build_components(cfg, settings, seeds, device)
    learner, replay = c.learner, c.replay

    # --- where things go: absolute paths, decided once
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    name = settings.experiment_name
    study = sweep.study if sweep else settings.study or f"{name}-{stamp}"
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    tracking_uri = resolve_tracking_uri(settings.tracking_uri)
    resumed = _load_resume(settings.resume, resolved, tracking_uri if log_cfg.mlflow else None, name)
    if resumed is not None:  # the resumed job's own folder, runs and study
        out, study = resumed["path"].parent, resumed["study"]
    else:
        out = Path(settings.output_dir or output_dir or Path.cwd() / "outputs" / name / stamp).resolve()
    _check_writable(out)
    variant = variant_of([o for o in overrides if not o.startswith("resume=")])
    tracker = (
        Tracker(tracking_uri, name, log_cfg.flush_every_s, log_cfg.server_wait_s)
        if log_cfg.mlflow
        else NullTracker()
    )
    checkpoint_path = out / POPULATION_CHECKPOINT
    if resumed is None:
        (out / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(resolved)))
        (out / "overrides.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(overrides)))
        sweep_tags = {"mlflow.parentRunId": sweep.parent_run_id} if sweep else {}
        if job_num is not None:
            sweep_tags["hydra.job.num"] = str(job_num)
        sweep_tags["resume_checkpoint"] = str(checkpoint_path)
        _start_runs(tracker, name, study, variant, seeds, overrides, resolved, out, sweep_tags)
    else:
        finished_before = set(resumed["results"]) | set(resumed["failed_agents"])
        tracker.attach(resumed["run_ids"], reopen=[k for k in range(K) if k not in finished_before])

    # --- per-agent state of the loop
    max_env_steps = budget.env_steps or sys.maxsize
    max_episodes = budget.episodes or sys.maxsize
    active = np.ones(K, dtype=bool)  # agents still within budget: they learn and log
    episodes_done = np.zeros(K, dtype=np.int64)
    episode_return = np.zeros(K)
    episode_length = np.zeros(K, dtype=np.int64)
    # per agent: (episode, return, length, env step at its end), kept for the summary and episodes.csv
    history: list[list[tuple[int, float, int, int]]] = [[] for _ in range(K)]
    # training statistics summed on the device and read once per logging window
    loss_sum = torch.zeros(K, device=device)
    q_sum = torch.zeros(K, device=device)
    window_updates, window_start, window_step = 0, time.perf_counter(), 0
    results: dict[int, AgentResult] = {}
    failures: dict[int, str] = {}  # seed -> why its agent stopped
    start = time.perf_counter()
    env_step = 0
    no_episode_ends = np.full(K, -1, dtype=np.int64)
    # The learner and the replay hold only the agents still training, in the order of `live`
    # (agent k sits in row row_of[k]): a finished agent stops costing compute while the others go on.
    live = np.arange(K)
    row_of = {k: k for k in range(K)}
    live_rngs = c.explore_rngs
    checkpoint_every = settings.checkpoint.every_env_steps
    stop: list[str] = []  # the name of a signal asking the job to stop (checked once per env step)
    bar_counts_episodes = bool(budget.episodes and not budget.env_steps)
    bar = tqdm(
        total=K * max_episodes if bar_counts_episodes else max_env_steps,
        unit="ep" if bar_counts_episodes else "step",
        desc=name,
        dynamic_ncols=True,
        disable=not log_cfg.progress,
    )
    last_bar = 0.0

    def finish(k: int) -> None:
        """Agent k's budget is spent: evaluate it, summarise, checkpoint, close its run."""
        wall = time.perf_counter() - start
        ret = c.evaluator.run(learner, [k], eval_cfg.episodes, eval_cfg.epsilon, row_of)[k]
        eval_mean = float(ret.mean()) if ret.size else float("nan")
        eval_std = float(ret.std()) if ret.size else float("nan")
        returns = np.array([h[1] for h in history[k]])
        summary = episode_summary(returns, c.spec.success_score)
        summary.update(
            final_eval_mean=eval_mean,
            final_eval_std=eval_std,
            wall_time_s=wall,
            env_steps=env_step,
            updates=learner.updates,
            env_steps_per_s=env_step / max(wall, 1e-9),
            solved=float(eval_mean >= c.spec.solved_score),
        )
        if ret.size:
            tracker.log_metrics(
                k, {"eval/return_mean": eval_mean, "eval/return_std": eval_std}, step=env_step
            )
        tracker.log_metrics(k, {f"summary/{key}": v for key, v in summary.items()}, step=env_step)
        agent_dir = out / f"seed{seeds[k]}"
        agent_dir.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(history[k], columns=["episode", "return", "length", "env_step"]).to_csv(
            agent_dir / "episodes.csv", index=False
        )
        row, rows = row_of[k], learner.num_agents
        policy = agent_slice(learner.online.state_dict(), row, rows)
        torch.save(policy, agent_dir / "policy.pt")
        ckpt = save_checkpoint(
            agent_dir / "checkpoint.pt",
            {
                "dqnrepro_version": __version__,
                "config": resolved,
                "seed": seeds[k],
                "run_id": tracker.runs[k],
                "env_step": env_step,
                "episodes": int(episodes_done[k]),
                "updates": learner.updates,
                "online": policy,
                "target": agent_slice(learner.target.state_dict(), row, rows),
                "optimizer": agent_slice(learner.optimizer.state_dict(), row, rows),
                "lr_schedule": learner.lr_schedule.state_dict() if learner.lr_schedule else None,
                "replay": agent_slice(replay.state_dict(), row, rows),
                "exploration_rng": c.explore_rngs[k].bit_generator.state,
            },
        )
        for path in ("episodes.csv", "policy.pt", "checkpoint.pt"):
            tracker.log_artifact(k, agent_dir / path)
        tracker.set_tags(k, {"checkpoint": str(ckpt)})
        tracker.end_run(k, "FINISHED")
        results[k] = AgentResult(seeds[k], tracker.runs[k], eval_mean, eval_std, summary, ckpt, returns)
        active[k] = False

    def save_population(finished: bool = False) -> Path:
        """Everything needed to continue exactly, written atomically; metrics flushed first, so the
        store holds every point up to this step."""
        tracker.flush()
        np_state = cast(tuple, np.random.get_state(legacy=True))
        payload = {
            "kind": "population",
            "dqnrepro_version": __version__,
            "config": resolved,
            "study": study,
            "run_ids": list(tracker.runs),
            "finished": finished,
            "env_step": env_step,
            "elapsed_s": time.perf_counter() - start,
            "active": torch.from_numpy(active.copy()),
            "episodes_done": torch.from_numpy(episodes_done.copy()),
            "episode_return": torch.from_numpy(episode_return.copy()),
            "episode_length": torch.from_numpy(episode_length.copy()),
            "history": [torch.tensor(h, dtype=torch.float64).reshape(-1, 4) for h in history],
            "loss_sum": loss_sum.cpu(),
            "q_sum": q_sum.cpu(),
            "window_updates": window_updates,
            "window_step": window_step,
            "results": {k: _result_state(r) for k, r in results.items()},
            "failures": dict(failures),
            "failed_agents": [k for k in range(K) if seeds[k] in failures],
            "live": torch.from_numpy(live.copy()),
            "obs": torch.from_numpy(np.array(obs)),
            "learner": learner.state_dict(),
            "replay": replay.state_dict(),
            "exploration_rngs": [g.bit_generator.state for g in c.explore_rngs],
            "envs": [env_state(e) for e in c.envs.envs],  # type: ignore[attr-defined]
            "evaluator": c.evaluator.state_dict(),
            "rng": {
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if device.type == "cuda" else [],
                "numpy": [np_state[0], torch.from_numpy(np_state[1].astype(np.int64)), *np_state[2:]],
                "python": random.getstate(),
            },
        }
        began = time.perf_counter()
        save_checkpoint(checkpoint_path, payload)
        write_stats.update(
            bytes=checkpoint_path.stat().st_size, write_s=round(time.perf_counter() - began, 3)
        )
        _write_metadata(finished)
        return checkpoint_path

    write_stats: dict[str, float] = {}

    def _write_metadata(finished: bool) -> None:
        write_population_metadata(
            checkpoint_path,
            {
                "config": resolved,
                "finished": finished,
                "env_step": env_step,
                "run_ids": list(tracker.runs),
                **write_stats,  # the last checkpoint's size and write time
            },
        )

    def fail(k: int, reason: str) -> None:
        """Agent k diverged: its run is FAILED with the reason; the other agents go on. The last
        population checkpoint, written while its weights were still finite, is kept for it."""
        tags = {"failed_at_env_step": str(env_step)}
        if checkpoint_path.is_file():
            last_good = out / f"seed{seeds[k]}" / "last_good_checkpoint.pt"
            last_good.parent.mkdir(parents=True, exist_ok=True)
            last_good.unlink(missing_ok=True)
            try:
                os.link(checkpoint_path, last_good)  # the next checkpoint replaces the name, not this file
            except OSError:
                shutil.copyfile(checkpoint_path, last_good)
            tags["last_good_checkpoint"] = str(last_good)
        tracker.set_tags(k, tags)
        tracker.end_run(k, "FAILED", reason)
        failures[seeds[k]] = reason
        active[k] = False

    def request_stop(signum: int, frame: object) -> None:
        stop.append(signal.Signals(signum).name)

    handled = [signal.SIGTERM, signal.SIGINT, *([signal.SIGUSR2] if hasattr(signal, "SIGUSR2") else [])]
    previous_handlers = {}
    if threading.current_thread() is threading.main_thread():
        previous_handlers = {sig: signal.signal(sig, request_stop) for sig in handled}

    try:
        obs, _ = c.envs.reset(seed=[stream_seed(s, "env") for s in seeds])  # type: ignore[arg-type]
        if resumed is not None:  # put every piece of state back where the checkpoint left it
            env_step, window_updates, window_step = (
                int(resumed["env_step"]),
                int(resumed["window_updates"]),
                int(resumed["window_step"]),
            )
            start = time.perf_counter() - float(resumed["elapsed_s"])
            active[:] = resumed["active"].numpy()
            episodes_done[:] = resumed["episodes_done"].numpy()
            episode_return[:] = resumed["episode_return"].numpy()
            episode_length[:] = resumed["episode_length"].numpy()
            history = [
                [(int(e), float(r), int(n), int(t)) for e, r, n, t in h.tolist()] for h in resumed["history"]
            ]
            results = {int(k): _result_from_state(v) for k, v in resumed["results"].items()}
            failures = {int(k): str(v) for k, v in resumed["failures"].items()}
            live = resumed["live"].numpy().copy()
            if live.size < K:
                learner.keep_agents(torch.as_tensor(live))
                replay.keep_agents(live)
            row_of = {int(k): j for j, k in enumerate(live)}
            live_rngs = [c.explore_rngs[k] for k in live]
            loss_sum, q_sum = resumed["loss_sum"].to(device), resumed["q_sum"].to(device)
            learner.load_state_dict(resumed["learner"])
            replay.load_state_dict(resumed["replay"])
            for g, saved in zip(c.explore_rngs, resumed["exploration_rngs"], strict=True):
                g.bit_generator.state = saved
            for env, saved in zip(c.envs.envs, resumed["envs"], strict=True):  # type: ignore[attr-defined]
                set_env_state(env, saved)
            c.evaluator.load_state_dict(resumed["evaluator"])
            obs = resumed["obs"].numpy().copy()
            rng_state = resumed["rng"]
            torch.set_rng_state(rng_state["torch"])
            if rng_state["cuda"]:
                torch.cuda.set_rng_state_all(rng_state["cuda"])
            name_, key, *rest = rng_state["numpy"]
            np.random.set_state((name_, key.numpy().astype(np.uint32), *rest))
            random.setstate(_tuples(rng_state["python"]))
            for k in np.flatnonzero(active).tolist():
                tracker.set_tags(k, {"resumed_at_env_step": str(env_step)})
            print(f"dqnrepro: resumed {resumed['path']} at env step {env_step}", file=sys.stderr)
        while active.any():
            # act: epsilon-greedy on the online network, each agent with its own random stream
            epsilon = c.exploration.epsilon(env_step)
            all_live = live.size == K
            net_obs = obs if all_live else obs[live]
            greedy = learner.greedy_actions(torch.as_tensor(net_obs, device=device)).cpu().numpy()
            actions = epsilon_greedy(greedy, epsilon, c.n_actions, live_rngs)
            if not all_live:  # the envs of finished agents idle along with action 0
                live_actions, actions = actions, np.zeros(K, dtype=actions.dtype)
                actions[live] = live_actions
            next_obs, reward, terminated, truncated, info = c.envs.step(actions)
            env_step += 1
            done = terminated | truncated
            # store: the true last observation of a finished episode, not the next episode's first;
            # terminal for learning may say more than the env (Atari: a lost life, the game goes on)
            transition = (
                obs,
                actions,
                c.reward_clip.transform(reward),
                final_observations(next_obs, done, info),
                c.spec.learning_terminated(terminated, info),
                truncated,
                done,
            )
            replay.add(*(transition if all_live else (x[live] for x in transition)))
            episode_return += reward
            episode_length += 1
            any_done = bool(done.any())
            episode_ends = no_episode_ends  # per agent: index of the episode that just ended, or -1
            if any_done:
                episode_ends = np.where(done, episodes_done, -1)
                for k in np.flatnonzero(done & active).tolist():
                    history[k].append(
                        (int(episodes_done[k]), float(episode_return[k]), int(episode_length[k]), env_step)
                    )
                    tracker.log_metrics(
                        k,
                        {
                            "episode/return": episode_return[k],
                            "episode/length": episode_length[k],
                            "episode/env_step": env_step,
                        },
                        step=int(episodes_done[k]),
                    )
                episodes_done += done
                episode_return[done], episode_length[done] = 0.0, 0
            obs = next_obs

            # learn, then update the target network
            if (
                env_step >= agent_cfg.learning_starts
                and len(replay) >= agent_cfg.batch_size
                and env_step % agent_cfg.train_every == 0
            ):
                for _ in range(agent_cfg.gradient_steps):
                    batch = replay.sample(agent_cfg.batch_size)
                    stats = learner.update(batch)
                    replay.update_priorities(batch, stats.td_error)  # prioritized replay only
                    loss_sum += stats.loss
                    q_sum += stats.q_mean
                    window_updates += 1
            c.target_update.maybe_update(
                env_step, episode_ends if all_live else episode_ends[live], learner.online, learner.target
            )
            if env_step == settings.debug.nan_weights_at_env_step and active[settings.debug.nan_agent]:
                with torch.no_grad():  # fault injection for tests: this agent's weights become NaN
                    learner.flat_online[row_of[settings.debug.nan_agent]] = float("nan")

            # log: one host sync per logging window, not per step
            if env_step % log_cfg.train_every_env_steps == 0:
                now = time.perf_counter()
                sps = (env_step - window_step) / max(now - window_start, 1e-9)
                losses = (loss_sum / max(window_updates, 1)).tolist()
                qs = (q_sum / max(window_updates, 1)).tolist()
                lr = float(learner.optimizer.param_groups[0]["lr"])
                for k in np.flatnonzero(active).tolist():
                    loss, q = losses[row_of[k]], qs[row_of[k]]
                    if window_updates and not (np.isfinite(loss) and np.isfinite(q)):
                        fail(k, f"non-finite loss ({loss}) or Q-value ({q}) by env step {env_step}")
                        continue
                    metrics = {
                        "train/epsilon": epsilon,
                        "train/sps": sps,
                        "train/updates": learner.updates,
                        "train/lr": lr,
                    }
                    if window_updates:
                        metrics.update({"train/loss": loss, "train/q_mean": q})
                    tracker.log_metrics(k, metrics, step=env_step)
                loss_sum.zero_()
                q_sum.zero_()
                window_updates, window_start, window_step = 0, now, env_step
            if eval_cfg.every_env_steps and env_step % eval_cfg.every_env_steps == 0:
                agents = np.flatnonzero(active).tolist()
                for k, ret in c.evaluator.run(
                    learner, agents, eval_cfg.episodes, eval_cfg.epsilon, row_of
                ).items():
                    tracker.log_metrics(
                        k, {"eval/return_mean": ret.mean(), "eval/return_std": ret.std()}, env_step
                    )

            # finish the agents whose budget is spent (only at an episode's end or the step limit)
            if any_done or env_step >= max_env_steps:
                spent = active & ((env_step >= max_env_steps) | (episodes_done >= max_episodes))
                for k in np.flatnonzero(spent).tolist():
                    finish(k)
            if active.any() and active.sum() < live.size:  # some agents finished or failed: drop them
                keep = np.array([row_of[k] for k in np.flatnonzero(active).tolist()])
                learner.keep_agents(torch.as_tensor(keep))
                replay.keep_agents(keep)
                keep_rows = torch.as_tensor(keep, device=device)
                loss_sum, q_sum = loss_sum[keep_rows], q_sum[keep_rows]
                live = np.flatnonzero(active)
                row_of = {int(k): j for j, k in enumerate(live)}
                live_rngs = [c.explore_rngs[k] for k in live]
            tracker.maybe_flush()
            if stop and active.any():  # a signal asked to stop: checkpoint, mark the runs KILLED, leave
                path = save_population()
                reason = f"stopped by {stop[0]} at env step {env_step}; resume with resume={path}"
                for k in np.flatnonzero(active).tolist():
                    tracker.end_run(k, "KILLED", reason)
                tracker.flush()
                raise TrainingInterrupted(stop[0], path)
            if checkpoint_every and env_step % checkpoint_every == 0 and active.any():
                finite = torch.isfinite(learner.flat_online).all(dim=1).tolist()
                for k in np.flatnonzero(active).tolist():
                    if not finite[row_of[k]]:  # never checkpoint a diverged agent as if it were good
                        fail(k, f"non-finite weights by env step {env_step}")
                save_population()
            now = time.perf_counter()
            if log_cfg.progress and (now - last_bar > 0.5 or not active.any()):
                last_bar = now
                recent = [h[-1][1] for h in history if h]
                bar.n = (
                    int(np.minimum(episodes_done, max_episodes).sum()) if bar_counts_episodes else env_step
                )
                bar.set_postfix(
                    step=str(env_step),
                    episodes=int(np.minimum(episodes_done, max_episodes).mean()),
                    eps=f"{epsilon:.3f}",
                    ret=f"{np.mean(recent):.1f}" if recent else "-",
                    sps=f"{env_step / max(now - start, 1e-9):.0f}",
                    refresh=False,
                )
                bar.refresh()
    except TrainingInterrupted:
        raise
    except BaseException as err:
        status = "KILLED" if isinstance(err, KeyboardInterrupt) else "FAILED"
        reason = "interrupted by the user" if status == "KILLED" else f"{type(err).__name__}: {err}"
        for k in np.flatnonzero(active).tolist():
            tracker.end_run(k, status, reason)
        tracker.close(out / "unsent.json")
        raise
    finally:
        for sig, handler in previous_handlers.items():
            signal.signal(sig, handler)
        bar.close()
        c.envs.close()
    if checkpoint_path.is_file():
        _write_metadata(finished=True)  # resume=auto never picks a finished job
    tracker.close(out / "unsent.json")

    if not results:
        raise FloatingPointError(
            "every agent failed: " + "; ".join(f"seed {s}: {r}" for s, r in failures.items())
        )
    return TrainResult(
        name,
        study,
        variant,
        tracker.tracking_uri,
        tracker.experiment_id,
        out,
        time.perf_counter() - start,
        env_step,
        [results[k] for k in sorted(results)],
        failures,
        settings.objective,
    )


def report(result: TrainResult) -> str:
    lines = [
        f"experiment {result.experiment_name!r}, study {result.study!r}, variant {result.variant!r}",
        f"  {len(result.agents)} agent(s), {result.env_steps} env steps each, {result.wall_time_s:.1f} s",
    ]
    for a in result.agents:
        s = a.summary
        lines.append(
            f"  seed {a.seed}: final eval {a.final_eval_mean:.1f} +- {a.final_eval_std:.1f}, "
            f"success rate {s.get('success_rate', 0):.1%}, last-100 mean {s.get('last100_mean', 0):.1f}, "
            f"run {a.run_id}"
        )
    for seed, reason in result.failed.items():
        lines.append(f"  seed {seed}: FAILED, {reason}")
    evals = np.array([a.final_eval_mean for a in result.agents])
    lines.append(f"  final eval over seeds: IQM {iqm(evals):.1f}, mean {evals.mean():.1f}")
    lines.append(f"  MLflow store: {result.tracking_uri} (experiment id {result.experiment_id})")
    if result.tracking_uri.startswith("sqlite:///"):
        lines.append(f"  open it: mlflow ui --backend-store-uri {result.tracking_uri} --host 127.0.0.1")
    lines.append(f"  checkpoints: {result.output_dir}/seed<N>/checkpoint.pt")
    return "\n".join(lines)


@hydra.main(version_base="1.3", config_path="../../conf", config_name="train")
def main(cfg: DictConfig) -> float:
    hc = HydraConfig.get()
    overrides = list(hc.overrides.task)
    sweep = SweepContext.from_env() if hc.mode == RunMode.MULTIRUN else None
    if sweep is None:
        try:
            result = run_training(cfg, overrides, output_dir=hc.runtime.output_dir)
        except ConfigError as err:
            print(f"dqnrepro: configuration error: {err}", file=sys.stderr)
            sys.exit(2)
        except TrainingInterrupted as stopped:
            print(f"dqnrepro: {stopped}", file=sys.stderr)
            sys.exit(128 + signal.Signals[stopped.signal_name].value)
        print(report(result))
        return result.objective
    # One job of a sweep: a failure is recorded for the sweep's summary instead of ending the sweep
    # (Hydra would stop at, and report, only the first failed job); the sweeper sees NaN.
    record = JobRecord(job_num=int(hc.job.num), overrides=overrides, variant=variant_of(overrides))
    try:
        result = run_training(cfg, overrides, hc.runtime.output_dir, sweep=sweep, job_num=record.job_num)
        record.status, record.objective = "FINISHED", result.objective
        record.final_evals = [a.final_eval_mean for a in result.agents]
        record.run_ids = [a.run_id for a in result.agents]
        record.wall_time_s = result.wall_time_s
        print(report(result))
    except TrainingInterrupted as stopped:
        # Pre-empted (SLURM sends SIGTERM or SIGUSR2): checkpointed; hand the signal on to whatever
        # handled it before (submitit's requeues the job, which then resumes with resume=auto).
        record.reason = str(stopped)
        record.write(sweep.records_dir)
        os.kill(os.getpid(), signal.Signals[stopped.signal_name].value)
        raise
    except Exception as err:
        record.reason = f"{type(err).__name__}: {err}"
        if isinstance(err, ConfigError):
            print(f"dqnrepro: configuration error: {err}", file=sys.stderr)
        else:
            traceback.print_exc()
    finally:
        record.write(sweep.records_dir)
    return record.objective


if __name__ == "__main__":
    main()
