"""Train a population of DQN agents, one MLflow run per agent.

    python -m dqnrepro.train +experiment=cartpole [group=option ...] [key=value ...]

The loop reads top to bottom in the order an agent lives it: act, step, store, learn, update the
target, log, finish. Every decision is a call to a component built from ``conf/``; the loop never
branches on a variant's name. All K agents step in lockstep (one env each); tensors carry a leading
agent axis.
"""

from __future__ import annotations

import copy
import sys
import time
import traceback
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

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
from dqnrepro.checkpoint import agent_slice, save_checkpoint
from dqnrepro.config import ConfigError, TopLevel, apply_command_line_choices, build, validate
from dqnrepro.envs import EnvSpec, final_observations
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
)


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
    out = Path(settings.output_dir or output_dir or Path.cwd() / "outputs" / name / stamp).resolve()
    out.mkdir(parents=True, exist_ok=True)
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    (out / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(resolved)))
    (out / "overrides.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(overrides)))
    variant = variant_of(overrides)
    tracker = (
        Tracker(resolve_tracking_uri(settings.tracking_uri), name, log_cfg.flush_every_s)
        if log_cfg.mlflow
        else NullTracker()
    )
    sweep_tags = {"mlflow.parentRunId": sweep.parent_run_id} if sweep else {}
    if job_num is not None:
        sweep_tags["hydra.job.num"] = str(job_num)
    _start_runs(tracker, name, study, variant, seeds, overrides, resolved, out, sweep_tags)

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

    def fail(k: int, reason: str) -> None:
        """Agent k diverged: its run is FAILED with the reason; the other agents go on."""
        tracker.set_tags(k, {"failed_at_env_step": str(env_step)})
        tracker.end_run(k, "FAILED", reason)
        failures[seeds[k]] = reason
        active[k] = False

    try:
        obs, _ = c.envs.reset(seed=[stream_seed(s, "env") for s in seeds])  # type: ignore[arg-type]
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
    except BaseException as err:
        status = "KILLED" if isinstance(err, KeyboardInterrupt) else "FAILED"
        reason = "interrupted by the user" if status == "KILLED" else f"{type(err).__name__}: {err}"
        for k in np.flatnonzero(active).tolist():
            tracker.end_run(k, status, reason)
        raise
    finally:
        bar.close()
        c.envs.close()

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
