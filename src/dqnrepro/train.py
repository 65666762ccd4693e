"""Train a population of DQN agents, one MLflow run per agent.

    python -m dqnrepro.train +experiment=cartpole [group=option ...] [key=value ...]

``run_training`` prepares the job (``job.py``: validate, build, output folder, resume lookup, runs),
restores a checkpoint if resuming, runs the loop, and returns the result. The loop (``train_loop``)
reads top to bottom in the order an agent lives each env step: act, step, store, learn, update the
target, log, finish, checkpoint; every decision is a call to a component built from ``conf/``, and the
loop never branches on a variant's name. All K agents step in lockstep, each in E envs of its own
(``env.num_envs``), so an iteration takes E env steps of every agent; tensors carry a leading agent
axis. With ``population_size`` S < K, S rows train at once and a queued seed takes the
row of each agent that finishes; every per-agent decision (exploration, learning, target updates, budget)
then reads that agent's own clock (``population.clock``). The loop's state is one object
(``state.LoopState``). Learning is the store's collector's (``collectors.py``: a replay memory's on
``agent.*``'s schedule, a rollout store's once per full rollout with its learner's targets), and the
loop tells its phases to observers (``observers.py``), which change nothing.
"""

# ruff: noqa: E402  (a command-line job starts MLflow's process before the imports below)
from __future__ import annotations

import os
import sys

from dqnrepro import fast, hydra_errors, uris, usage

if __name__ == "__main__":  # a store's password leaves the command line before Hydra records it
    sys.argv[1:] = uris.credentials_to_environment(sys.argv[1:], os.environ)
if __name__ == "__main__" and usage.HELP_FLAGS & set(sys.argv[1:]):  # read from the config files
    sys.exit(print(usage.help_text(sys.argv[1:])))
if __name__ == "__main__" and not {"-m", "--multirun"} & set(sys.argv[1:]) and not fast.off_in(sys.argv[1:]):
    # A fast path (dqnrepro.fast): MLflow's import (longer than torch's) runs in its own process while this
    # one imports torch, composes the config and builds the components (a sweep's launcher uses MLflow)
    from dqnrepro.fast import tracker_process

    tracker_process.prestart()

import errno
import gc
import signal
import traceback
from collections.abc import Sequence
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from dqnrepro.build import Components
from dqnrepro.checkpoint import CheckpointError
from dqnrepro.checkpointer import PopulationCheckpointer
from dqnrepro.config.schema import DebugSettings
from dqnrepro.config_files import CONF_DIR
from dqnrepro.console import say
from dqnrepro.costs import CpuShare, SolveTimes
from dqnrepro.ending import TrainResult, report
from dqnrepro.envs import final_observations, step_only_active
from dqnrepro.errors import ConfigError
from dqnrepro.hydra_folder import run_folder
from dqnrepro.job import Job, prepare_job, variant_of
from dqnrepro.lifecycle import AgentLifecycle, TrainingInterrupted, stop_signals
from dqnrepro.monitor import Monitor
from dqnrepro.observers import LoopObserver, Phases, TrackerHeartbeat
from dqnrepro.population import Population
from dqnrepro.seeding import env_seeds
from dqnrepro.state import AgentResult, Episodes, LogWindow, LoopState
from dqnrepro.sweep import JobRecord, SweepContext
from dqnrepro.tracking import redact_overrides

__all__ = ["AgentResult", "TrainResult", "TrainingInterrupted", "report", "run_training", "variant_of"]


def run_training(
    cfg: DictConfig,
    overrides: list[str] | None = None,
    output_dir: str | Path | None = None,
    sweep: SweepContext | None = None,
    job_num: int | None = None,
) -> TrainResult:
    """Prepare the job, restore it if resuming, run the loop, return what the agents reached."""
    job, components = prepare_job(cfg, list(overrides or []), output_dir, sweep, job_num)
    try:
        return train_job(job, components)
    finally:
        for lock in job.locks:  # everything is logged and saved: the folder and runs are free again
            lock.release()


def train_job(job: Job, components: Components, observers: Sequence[LoopObserver] = ()) -> TrainResult:
    """Restore the prepared job if it resumes, run the loop, return what the agents reached. The loop
    tells its phases to ``observers`` (``observers.py``: they change nothing), then to the tracker's
    heartbeat and to what a ``debug.*`` key asks for."""
    state = initial_state(job, components)
    phases = Phases([*observers, TrackerHeartbeat(job.tracker), *debug_observers(job.settings.debug)], state)
    checkpointer = PopulationCheckpointer(
        job.checkpoint_path,
        job.tracker,
        job.seeds,
        job.resolved,
        job.study,
        job.settings.checkpoint.every_env_steps,
    )
    lifecycle = AgentLifecycle(job, job.settings.budget, job.settings.eval, state, checkpointer, phases)
    monitor = Monitor(job.tracker, job.seeds, job.display_name, job.settings, state, lifecycle)
    with stop_signals() as stop:
        try:
            seeds = [s for seed in job.seeds for s in env_seeds(seed, components.spec.num_envs)]
            state.obs, _ = components.envs.reset(seed=seeds)  # type: ignore[arg-type]
            if job.resumed is not None:
                restore(job, state, lifecycle)
            train_loop(state, monitor, lifecycle, stop)
        except TrainingInterrupted:
            raise
        except BaseException as err:
            lifecycle.abort(err)
            raise
        finally:
            monitor.close()
            components.envs.close()
        lifecycle.close(stop)
    return result_of(job, state)


def debug_observers(debug: DebugSettings) -> list[LoopObserver]:
    """The test-only observers the ``debug.*`` keys ask for (``dqnrepro.testing``); with none set, that
    module is not even imported."""
    if debug.nan_weights_at_env_step is None:
        return []
    from dqnrepro.testing.faults import FaultInjection

    return [FaultInjection(debug)]


def initial_state(job: Job, components: Components) -> LoopState:
    K, rows, E = len(job.seeds), job.settings.rows, components.spec.num_envs
    population = Population(
        job.seeds, components.explore_rngs, components.n_actions, components.device, rows, E
    )
    window = LogWindow.empty(rows, components.device)
    state = LoopState(
        components,
        population,
        Episodes.empty(K, E),
        window,
        obs=np.zeros(0),
        cpu=CpuShare(K),
        solve=SolveTimes.empty(K),
    )
    step_only_active(components.envs, population.active)  # waiting and finished agents' envs idle
    if population.refills:  # rows are handed on: each keeps its own clock
        components.learner.enable_agent_clocks()
        state.entered_s = np.zeros(K)
    return state


def restore(job: Job, state: LoopState, lifecycle: AgentLifecycle) -> None:
    """Put every piece of state back where the resumed checkpoint left it, then reopen its runs (a
    checkpoint that does not fit this job is refused before any run is touched); an agent whose run
    FINISHED after the checkpoint keeps that result and is not trained again."""
    assert job.resumed is not None
    try:
        state.load_state_dict(job.resumed)
    except Exception as err:
        raise CheckpointError(
            f"resume: {str(job.resumed['path'])!r} does not fit this job ({type(err).__name__}: "
            f"{str(err)[:300]}); resume from another checkpoint, or start afresh"
        ) from None
    lifecycle.keep_finished(job.reopen_runs())
    for k in state.population.active_agents():
        job.tracker.set_tags(job.seeds[k], {"resumed_at_env_step": str(state.env_step)})
    say(f"dqnrepro: resumed {job.resumed['path']} at env step {state.env_step}", error=True)


def train_loop(state: LoopState, monitor: Monitor, lifecycle: AgentLifecycle, stop: list[str]) -> None:
    """Every env step of every agent until each has spent its budget (or failed): each iteration steps
    every agent's E envs once."""
    c, population, phases = state.components, state.population, lifecycle.phases
    holders = state.holders()  # the same objects all along (a window replaces its tensors, not itself)
    while population.active.any():
        schedule = population.clock(state.env_step).per_row(c.exploration.schedule)  # one per row
        actions = population.act(c.learner, c.exploration, state.obs, schedule)
        phases.env_step_start()
        next_obs, reward, terminated, truncated, info = c.envs.step(actions)
        state.env_step += population.envs_per_agent
        clock = population.clock(state.env_step)  # each row's agent's own env steps
        done = terminated | truncated
        phases.env_step_end(done)
        store(c, population, state.obs, actions, reward, next_obs, terminated, truncated, done, info)
        episode_ends = monitor.count_episodes(reward, done, clock)
        state.obs = next_obs
        c.collector.learn(clock, state.window, phases)  # a learning phase if one is due: the store's own
        c.target_update.maybe_update(
            clock,
            episode_ends.live_part(None if population.all_live else population.live),
            c.learner.online,
            c.learner.target,
        )
        phases.learning_end(clock)
        monitor.log(schedule, clock)
        lifecycle.finish_spent(clock, any_episode_ended=bool(done.any()))
        lifecycle.refill()  # a queued seed takes the row of each agent that finished
        population.drop_retired(holders)
        if stop and population.active.any():
            lifecycle.interrupt(stop[0])
        lifecycle.checkpoint_if_due(clock)
        monitor.progress(schedule)
        phases.iteration_end(clock)  # the tracker's flush and lease heartbeat among them


def store(
    c: Components,
    population: Population,
    obs: np.ndarray,
    actions: np.ndarray,
    reward: np.ndarray,
    next_obs: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    info: dict,
) -> None:
    """Store the live agents' transitions: the true last observation of a finished episode, not the
    next episode's first; terminal for learning may say more than the env (Atari: a lost life, the game
    goes on); the reward as the reward_clip group transforms it."""
    transition = (
        obs,
        actions,
        c.reward_clip.transform(reward),
        final_observations(next_obs, done, info),
        c.spec.learning_terminated(terminated, info),
        truncated,
        done,
    )
    c.replay.add(*(population.live_envs_part(x) for x in transition))


def result_of(job: Job, state: LoopState) -> TrainResult:
    if not state.results:
        raise FloatingPointError(
            "every agent failed: " + "; ".join(f"seed {s}: {r}" for s, r in state.failures.items())
        )
    return TrainResult(
        job.name,
        job.study,
        job.variant,
        job.tracker.tracking_uri,
        job.tracker.experiment_id,
        job.out,
        state.elapsed_s,
        max(int(r.summary["env_steps"]) for r in state.results.values())
        if state.population.refills
        else state.env_step,
        [state.results[s] for s in sorted(state.results)],
        dict(state.failures),
        job.settings.objective,
        state.components.spec.id,
        float(state.components.spec.solved_score),
        int(job.settings.eval.episodes),
        float(state.components.spec.success_score),
    )


DISK_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS)  # said in one line, not as a traceback


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="train")
def main(cfg: DictConfig) -> float:
    hc = HydraConfig.get()
    overrides = list(hc.overrides.task)
    sweep = SweepContext.from_env() if hc.mode == RunMode.MULTIRUN else None
    if sweep is None:
        try:
            result = run_training(cfg, overrides, output_dir=run_folder() or hc.runtime.output_dir)
        except ConfigError as err:
            say(f"dqnrepro: configuration error: {err}", error=True)
            sys.exit(2)
        except TrainingInterrupted as stopped:
            say(f"dqnrepro: {stopped}", error=True)
            sys.exit(128 + signal.Signals[stopped.signal_name].value)
        except OSError as err:
            if err.errno not in DISK_ERRORS:
                raise
            say(f"dqnrepro: {err.strerror}", error=True)  # the runs are FAILED with this reason
            sys.exit(1)
        say(report(result))
        return result.objective
    # One job of a sweep: a failure is recorded for the sweep's summary instead of ending the sweep
    # (Hydra would stop at, and report, only the first failed job); the sweeper sees NaN.
    logged = redact_overrides(overrides)  # no store's password in the sweep's records
    record = JobRecord(job_num=int(hc.job.num), overrides=logged, variant=variant_of(overrides))
    try:
        result = run_training(cfg, overrides, hc.runtime.output_dir, sweep=sweep, job_num=record.job_num)
        record.status, record.objective = "FINISHED", result.objective
        record.final_evals = [a.final_eval_mean for a in result.agents]
        record.solved = [a.final_eval_mean >= result.solved_score for a in result.agents]
        record.run_ids = [a.run_id for a in result.agents]
        record.wall_time_s = result.wall_time_s
        say(report(result))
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
            say(f"dqnrepro: configuration error: {err}", error=True)
        else:
            traceback.print_exc()
    finally:
        record.write(sweep.records_dir)
    return record.objective


if __name__ == "__main__":
    try:
        hydra_errors.run_main(main)  # a misspelt key, preset or option said in one line, with the real names
    finally:
        # Everything is written by now; the interpreter's exit would walk torch's objects once more in
        # its last garbage collection: frozen objects are left out of it.
        gc.freeze()
