"""How an agent leaves the population, and how the job stops.

- ``refill``: a queued seed takes the row of an agent that finished or failed (fresh weights, optimiser
  state, replay row and streams from that seed; its MLflow run starts now).
- ``finish``: its budget is spent: final evaluation, summary, ``seed<N>/`` files (episodes.csv,
  policy.pt, checkpoint.pt), its run FINISHED.
- ``fail``: its numbers stopped being finite: its run FAILED with the reason, its last good
  population checkpoint kept; the other agents go on.
- ``interrupt``: a stop signal (SIGTERM, SIGINT, SIGUSR2): the population checkpointed, the runs
  KILLED with the command that resumes them, ``TrainingInterrupted`` raised.
- ``abort``: anything else raised in the loop: the runs KILLED (Ctrl-C) or FAILED, what is unsent saved.

``stop_signals`` turns the stop signals into a request the loop reads once per env step. Evaluations and
checkpoints are told to the loop's observers (``observers.Phases``).
"""

from __future__ import annotations

import contextlib
import csv
import io
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import NoReturn, Protocol

import numpy as np

from dqnrepro import __version__
from dqnrepro.checkpoint import save_checkpoint
from dqnrepro.checkpointer import PopulationCheckpointer
from dqnrepro.clocks import Clock
from dqnrepro.config.schema import Budget, EvalSettings
from dqnrepro.console import note, say
from dqnrepro.errors import ConfigError
from dqnrepro.files import atomic_write_text
from dqnrepro.learners import agent_slice
from dqnrepro.observers import Phases
from dqnrepro.policy import BEST_MODEL, BEST_POLICY, best_so_far, policy_spec, save_policy
from dqnrepro.seeding import env_seeds
from dqnrepro.state import AgentResult, LoopState, episodes_csv
from dqnrepro.summary import episode_summary
from dqnrepro.tracking import RunTracker
from dqnrepro.video import write_gif


class AgentRecords(Protocol):
    """Where an agent's end is written (``job.Job`` is one): its seed, its MLflow run (started when a
    queued seed takes a row), the job's config, its ``seed<N>/`` folder, and the job's folder."""

    seeds: list[int]
    tracker: RunTracker
    resolved: dict
    out: Path

    def agent_dir(self, seed: int, make: bool = True) -> Path: ...

    def start_agent_runs(self, seeds: list[int]) -> None: ...


class TrainingInterrupted(Exception):
    """SIGTERM / SIGINT / SIGUSR2 arrived: a checkpoint was written and the runs marked KILLED."""

    def __init__(self, signal_name: str, checkpoint: object) -> None:
        super().__init__(f"{signal_name}: stopped; resume with resume={checkpoint}")
        self.signal_name, self.checkpoint = signal_name, checkpoint


# summary metrics of an agent whose final evaluation solved: its env steps, wall and core seconds until
# its first periodic evaluation reached the env's solved_score (the evaluation's cost included)
TIME_TO_SOLVE = ("time_to_solve_env_steps", "time_to_solve_wall_s", "time_to_solve_core_s")

STOP_SIGNALS = [signal.SIGTERM, signal.SIGINT, *([signal.SIGUSR2] if hasattr(signal, "SIGUSR2") else [])]


@contextlib.contextmanager
def stop_signals() -> Iterator[list[str]]:
    """While inside: a stop signal appends its name to the yielded list instead of ending the process
    (the loop checkpoints and leaves at the end of its env step). Only the main thread can do this."""
    requested: list[str] = []

    def request_stop(signum: int, frame: object) -> None:
        requested.append(signal.Signals(signum).name)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {sig: signal.signal(sig, request_stop) for sig in STOP_SIGNALS}
    try:
        yield requested
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def episode_returns_of(path: Path) -> np.ndarray:
    """The returns in an agent's ``episodes.csv`` (none if the file is not there: a copied folder)."""
    try:
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
        return np.array([float(row["return"] or "nan") for row in rows], dtype=np.float64)
    except FileNotFoundError:
        return np.zeros(0)
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"resume: {str(path)!r} is not an episodes.csv of dqnrepro ({err})") from None


class AgentLifecycle:
    def __init__(
        self,
        records: AgentRecords,
        budget: Budget,
        eval_settings: EvalSettings,
        state: LoopState,
        checkpointer: PopulationCheckpointer,
        phases: Phases,
    ) -> None:
        self.records, self.state, self.checkpointer = records, state, checkpointer
        self.phases = phases  # the loop's observers (observers.py): evaluations and checkpoints
        self.eval_settings = eval_settings
        self.max_env_steps = budget.env_steps  # None: no limit
        self.max_episodes = budget.episodes
        self.best: dict[int, float] = {}  # eval.keep_best: seed -> its best periodic evaluation so far

    def finish_spent(self, clock: Clock, any_episode_ended: bool) -> None:
        """Finish the agents whose budget is spent (checked only at an episode's end or the step limit),
        each on its own clock."""
        state, limit = self.state, self.max_env_steps
        if not (any_episode_ended or (limit is not None and clock.any_agent_reached(limit))):
            return
        at_limit = clock.agents_reached(limit) if limit is not None else False
        spent = state.population.active & (
            at_limit | (self.max_episodes is not None and state.episodes.done >= self.max_episodes)
        )
        for k in spent.nonzero()[0].tolist():
            self.finish(k)

    def refill(self) -> None:
        """Each row whose agent retired during this env step goes to the next queued seed, which starts
        there afresh: its initial weights, an empty replay row, its own streams, a fresh episode."""
        population = self.state.population
        if not population.refills:
            return
        queued = population.queued()
        if not queued:
            return
        for row in population.retired_rows():
            if not queued:
                return
            self.enter(queued.pop(0), row)

    def keep_finished(self, finished: dict[int, dict[str, float]]) -> None:
        """A resumed job: the agents whose runs FINISHED after its checkpoint (seed -> the run's metrics)
        keep what they reached, read back from the run and the agent's folder, and are not trained
        again; their rows go to queued seeds as if they had just finished."""
        records, state = self.records, self.state
        for seed, metrics in finished.items():
            k = records.seeds.index(seed)
            summary = {
                key.removeprefix("summary/"): v for key, v in metrics.items() if key.startswith("summary/")
            }
            agent_dir = records.agent_dir(seed, make=False)
            state.results[seed] = AgentResult(
                seed,
                records.tracker.runs[seed],
                summary.get("final_eval_mean", float("nan")),
                summary.get("final_eval_std", float("nan")),
                summary,
                agent_dir / "checkpoint.pt",
                episode_returns_of(agent_dir / "episodes.csv"),
            )
            state.population.retire(k)
            say(f"dqnrepro: seed {seed} finished after the checkpoint; its result stands", error=True)
        if finished:
            self.refill()
            state.population.drop_retired(state.holders())

    def enter(self, k: int, row: int) -> None:
        records, state, c = self.records, self.state, self.state.components
        seed = records.seeds[k]
        newcomer = c.newcomer(seed)
        c.learner.reset_row(row, newcomer.online, newcomer.agent_streams)
        c.replay.reset_row(row, newcomer.replay_generator)
        state.window.reset_row(row)
        state.cpu.charge(state.population.active)  # the time so far is the agents' who were active
        state.cpu.start(k)
        state.solve.start(k)
        state.population.enter(k, row, state.env_step)
        state.episodes.start(k)
        state.entered_s[k] = state.elapsed_s
        for i, env_seed in zip(state.population.envs_of(k), env_seeds(seed, c.spec.num_envs), strict=True):
            state.obs[i], _ = c.envs.envs[i].reset(seed=env_seed)  # type: ignore[attr-defined]
        records.start_agent_runs([seed])

    def write_videos(self, k: int, agent_dir: Path) -> list[Path]:
        """Agent k's recorded evaluation episodes as GIFs: eval_video.gif, then eval_video_1.gif, ..."""
        c, settings = self.state.components, self.eval_settings
        paths = []
        for i, frames in enumerate(c.evaluator.recorded.get(k, [])):
            path = agent_dir / ("eval_video.gif" if i == 0 else f"eval_video_{i}.gif")
            fps = c.spec.video_fps(c.evaluator.env_of(k))
            paths.append(write_gif(frames, path, fps, settings.video_max_width))
        c.evaluator.recorded.pop(k, None)  # the frames are written: free them
        return paths

    def finish(self, k: int) -> None:
        """Agent k's budget is spent: evaluate it, summarise, write its files, close its run."""
        records, state, c = self.records, self.state, self.state.components
        seed, row, tracker = records.seeds[k], state.population.row(k), records.tracker
        env_step = state.clock().agent(k)  # its own env steps
        wall = state.agent_elapsed_s(k)
        settings = self.eval_settings
        record = settings.video_episodes if settings.video else 0
        self.phases.evaluation_start([k])
        returns_of = c.evaluator.run(
            c.learner,
            [k],
            [row],
            settings.episodes,
            settings.epsilon,
            record,
            settings.video_max_frames,
            settings.video_max_width,
        )
        self.phases.evaluation_end(returns_of)
        ret = returns_of[k]
        eval_mean = float(ret.mean()) if ret.size else float("nan")
        eval_std = float(ret.std()) if ret.size else float("nan")
        state.cpu.charge(state.population.active)  # its final evaluation included
        returns = state.episodes.returns(k)
        summary = episode_summary(returns, c.spec.success_score)
        solved = eval_mean >= c.spec.solved_score
        summary.update(
            final_eval_mean=eval_mean,
            final_eval_std=eval_std,
            wall_time_s=wall,
            env_steps=env_step,
            updates=int(c.learner.updates[row]),
            env_steps_per_s=env_step / max(wall, 1e-9),
            solved=float(solved),
            core_s=float(state.cpu.core_s[k]),
        )
        if solved:
            summary.update(self.time_to_solve(k, env_step))
        if ret.size:
            tracker.log_metrics(seed, {"eval/return_mean": eval_mean, "eval/return_std": eval_std}, env_step)
        tracker.log_metrics(seed, {f"summary/{key}": v for key, v in summary.items()}, step=env_step)
        agent_dir = records.agent_dir(seed)
        atomic_write_text(agent_dir / "episodes.csv", episodes_csv(state.episodes.history[k]))
        learned = c.learner.agent_state(row)
        policy = save_policy(
            agent_dir / "policy.pt", self.policy_spec(k, env_step, eval_mean), learned["online"]
        )
        checkpoint = save_checkpoint(
            agent_dir / "checkpoint.pt",
            {
                "dqnrepro_version": __version__,
                "config": records.resolved,
                "seed": seed,
                "run_id": tracker.runs[seed],
                "env_step": env_step,
                "episodes": int(state.episodes.done[k]),
                "updates": int(c.learner.updates[row]),
                **learned,  # online, target, optimizer, lr_schedule: this agent's, per layer
                "replay": agent_slice(c.replay.state_dict(), row, c.learner.num_agents),
                "exploration_rng": state.population.explore_rngs[k].bit_generator.state,
            },
        )
        videos = self.write_videos(k, agent_dir)
        for path in [agent_dir / name for name in ("episodes.csv", "policy.pt", "checkpoint.pt")] + videos:
            tracker.log_artifact(seed, path)
        tracker.log_model(seed, policy, step=env_step)
        if (agent_dir / BEST_POLICY).is_file():
            tracker.log_model(seed, agent_dir / BEST_POLICY, step=env_step, name=BEST_MODEL)
        tracker.set_tags(seed, {"checkpoint": str(checkpoint)})
        tracker.end_run(seed, "FINISHED")
        note(
            f"seed {seed} finished at env step {env_step}: final eval {eval_mean:.1f} +- {eval_std:.1f} "
            f"({'solved' if solved else 'not solved'}), run {tracker.runs[seed]}, {agent_dir}"
        )
        state.results[seed] = AgentResult(
            seed, tracker.runs[seed], eval_mean, eval_std, summary, checkpoint, returns
        )
        state.population.retire(k)

    def keep_if_best(self, k: int, eval_mean: float, env_step: int) -> None:
        """``eval.keep_best``: agent k's policy at its best periodic evaluation so far, written atomically
        to ``seed<N>/best_policy.pt`` (a resumed job reads the best so far back from that file)."""
        seed = self.records.seeds[k]
        path = self.records.agent_dir(seed) / BEST_POLICY
        if seed not in self.best:
            self.best[seed] = best_so_far(path)
        if not eval_mean > self.best[seed]:
            return
        self.best[seed] = eval_mean
        learner = self.state.components.learner
        online = agent_slice(learner.online.state_dict(), self.state.population.row(k), learner.num_agents)
        save_policy(path, self.policy_spec(k, env_step, eval_mean, "best periodic evaluation"), online)

    def policy_spec(self, k: int, env_step: int, eval_mean: float, which: str = "final evaluation") -> dict:
        """What agent k's policy file says of itself (``policy.policy_spec``) and where it came from."""
        records, c = self.records, self.state.components
        resolved, seed = records.resolved, records.seeds[k]
        trained = {
            "seed": seed,
            "run_id": records.tracker.runs[seed],
            "experiment": resolved.get("experiment_name"),
            "study": resolved.get("study"),
            "env_steps": env_step,
            "eval_mean": eval_mean,
            "evaluation": which,
        }
        evaluator = c.evaluator
        return policy_spec(resolved, evaluator.obs_shape, evaluator.obs_dtype, c.n_actions, trained)

    def time_to_solve(self, k: int, env_step: int) -> dict[str, float]:
        """Agent k solved (its final evaluation reached the threshold): its time to solve is its first
        periodic evaluation that reached it, or, if none did (or none ran), its whole run."""
        state = self.state
        if state.solve.reached(k):
            times = (
                int(state.solve.env_steps[k]),
                float(state.solve.wall_s[k]),
                float(state.solve.core_s[k]),
            )
        else:
            times = (env_step, state.agent_elapsed_s(k), float(state.cpu.core_s[k]))
        return dict(zip(TIME_TO_SOLVE, times, strict=True))

    def fail(self, k: int, reason: str) -> None:
        """Agent k diverged: its run is FAILED with the reason; the other agents go on. The last
        population checkpoint, written while its weights were still finite, is kept for it."""
        seed, tracker = self.records.seeds[k], self.records.tracker
        tags = {"failed_at_env_step": str(self.state.clock().agent(k))}
        last_good = self.checkpointer.keep_last_good(self.records.agent_dir(seed))
        if last_good is not None:
            tags["last_good_checkpoint"] = str(last_good)
        tracker.set_tags(seed, tags)
        tracker.end_run(seed, "FAILED", reason)
        self.state.cpu.charge(self.state.population.active)
        self.state.failures[seed] = reason
        self.state.population.retire(k)

    def fail_nonfinite_weights(self) -> None:
        """Fail every active agent whose online weights are not all finite (one host sync)."""
        finite = self.state.components.learner.finite_rows()
        for k in self.state.population.active_agents():
            if not finite[self.state.population.row(k)]:
                self.fail(k, f"non-finite weights by env step {self.state.env_step}")

    def checkpoint_if_due(self, clock: Clock) -> None:
        """A population checkpoint every ``checkpoint.every_env_steps``; never of a diverged agent as
        if it were good."""
        if self.checkpointer.due(clock) and self.state.population.active.any():
            self.fail_nonfinite_weights()
            self.checkpoint_now()

    def checkpoint_now(self) -> Path:
        """The population checkpoint, written now (its observers told before and after)."""
        self.phases.checkpoint_start()
        path = self.checkpointer.save(self.state)
        self.phases.checkpoint_end(path)
        return path

    def interrupt(self, signal_name: str) -> NoReturn:
        """A signal asked to stop: checkpoint, mark the runs KILLED, leave."""
        path = self.checkpoint_now()
        reason = f"stopped by {signal_name} at env step {self.state.env_step}; resume with resume={path}"
        for k in self.state.population.active_agents():
            self.records.tracker.end_run(self.records.seeds[k], "KILLED", reason)
        # no time to wait for an absent server (SLURM kills ~30 s after SIGTERM): one try, then the file
        self.records.tracker.close(self.records.out / "unsent.json", give_up=lambda: True)
        raise TrainingInterrupted(signal_name, path)

    def abort(self, err: BaseException) -> None:
        """The loop raised: the active agents' runs end KILLED (Ctrl-C) or FAILED, nothing logged lost."""
        status = "KILLED" if isinstance(err, KeyboardInterrupt) else "FAILED"
        reason = "interrupted by the user" if status == "KILLED" else f"{type(err).__name__}: {err}"
        tracker = self.records.tracker
        for k in self.state.population.active_agents():
            if self.records.seeds[k] in tracker.runs:  # a resumed job's runs reopen after its load
                tracker.end_run(self.records.seeds[k], status, reason)
        tracker.close(self.records.out / "unsent.json", give_up=lambda: status == "KILLED")

    def close(self, stop: list[str]) -> None:
        """Every agent is done: ``resume=auto`` never picks this job again; what is unsent saved (at
        once if a stop signal arrives while waiting for an absent tracking server)."""
        if self.checkpointer.path.is_file():
            self.checkpointer.write_metadata(True, self.state.env_step)
        self.records.tracker.close(self.records.out / "unsent.json", give_up=lambda: bool(stop))
