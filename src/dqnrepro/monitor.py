"""What the loop reports while it runs: episode metrics, the logging window (``train/*``), periodic
evaluation (``eval/*``), the divergence check, and the progress bar.

One host sync per logging window: the training statistics are summed on the device (``LogWindow``)
and read here once per ``logging.train_every_env_steps``. Divergence is checked on its own cadence
(``divergence.check_every_env_steps``: the weights of every agent), or, by default, at each logging
window on the window's mean loss and Q-value.

In a refilling population (``population_size`` < ``num_seeds``) each agent's metrics are at its own env
steps: evaluation on its own cadence, the logging window at the loop's (its means over the updates
each row's agent made in it).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from tqdm import tqdm

from dqnrepro.clocks import Clock, EpisodeEnds
from dqnrepro.config.schema import TopLevel
from dqnrepro.console import note
from dqnrepro.lifecycle import AgentLifecycle
from dqnrepro.state import LoopState
from dqnrepro.tracking import RunTracker

# What the bar shows, first the numbers a reader watches (in the description, which is never cut): the
# recent training return, episodes, the exploration value, env steps per second; then the bar and the
# steps left. At 80 columns the bar keeps about ten characters.
BAR_FORMAT = "{desc} {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {remaining}"


class Monitor:
    def __init__(
        self,
        tracker: RunTracker,
        seeds: list[int],
        name: str,
        settings: TopLevel,
        state: LoopState,
        lifecycle: AgentLifecycle,
    ) -> None:
        self.tracker, self.seeds, self.state, self.lifecycle = tracker, seeds, state, lifecycle
        self.eval_settings = settings.eval
        self.log_every = settings.logging.train_every_env_steps
        self.eval_every = settings.eval.every_env_steps
        self.stop_when_solved = settings.budget.stop_when_solved
        self.stop_score = settings.budget.stop_score
        self.confirm_episodes = settings.budget.confirm_episodes
        self.last_confirm: dict[int, float] = {}  # each agent's last confirming evaluation's mean
        self.divergence_every = settings.divergence.check_every_env_steps
        budget = settings.budget
        self.bar_counts_episodes = bool(budget.episodes and not budget.env_steps)
        self.max_episodes = budget.episodes or 0
        self.show_progress = settings.logging.progress
        # env steps: the loop's, over as many rounds of rows as the seeds need
        rounds = -(-len(seeds) // settings.rows)
        self.name = name
        self.bar = tqdm(
            total=len(seeds) * self.max_episodes
            if self.bar_counts_episodes
            else (budget.env_steps or 0) * rounds,
            unit="ep" if self.bar_counts_episodes else "step",
            desc=f"{name} ret -",  # the return, once an episode has ended
            dynamic_ncols=True,
            disable=not self.show_progress,
            bar_format=BAR_FORMAT,
        )
        self.last_bar = 0.0

    def count_episodes(self, reward: np.ndarray, done: np.ndarray, clock: Clock) -> EpisodeEnds:
        """Count the step in every env's episode and log the episodes that ended; returns, per agent,
        which episodes just ended (what episode-period target updates read)."""
        state = self.state
        ends, ended = state.episodes.step(reward, done, clock, state.population.active)
        for k, record in ended:
            self.tracker.log_metrics(
                self.seeds[k],
                {
                    "episode/return": record.episode_return,
                    "episode/length": record.length,
                    "episode/env_step": record.env_step,
                },
                step=record.episode,
            )
        return ends

    def log(self, schedule: list[float], clock: Clock) -> None:
        """The step's reporting: divergence on its own cadence, the logging window, periodic evaluation
        (on each row's agent's own clock)."""
        if self.divergence_every is not None and clock.loop_due(self.divergence_every):
            self.lifecycle.fail_nonfinite_weights()
        if clock.loop_due(self.log_every):
            self.log_window(schedule, clock)
        if self.eval_every and (due := clock.due(self.eval_every)):
            population = self.state.population
            if due.every:
                self.evaluate(population.active_agents(), clock)
            else:
                self.evaluate([int(k) for k in population.live[due.index] if population.active[k]], clock)

    def log_window(self, schedule: list[float], clock: Clock) -> None:
        """Each active agent's window: its exploration rule's value (``train/epsilon``, ...), speed,
        updates, lr, and the window's mean loss and Q."""
        state, window, learner = self.state, self.state.window, self.state.components.learner
        rule = state.components.exploration.logged_as
        env_step, now = state.env_step, time.perf_counter()
        sps = (env_step - window.start_step) / max(now - window.started, 1e-9)
        losses, qs = window.means()
        extras = window.extra_means()
        row_updates = window.row_updates()
        for k in state.population.active_agents():
            row = state.population.row(k)
            loss, q = losses[row], qs[row]
            nonfinite = not (np.isfinite(loss) and np.isfinite(q))
            if self.divergence_every is None and row_updates[row] and nonfinite:
                self.lifecycle.fail(k, f"non-finite loss ({loss}) or Q-value ({q}) by env step {env_step}")
                continue
            metrics = {
                f"train/{rule}": schedule[row],
                "train/sps": sps,
                "train/updates": int(learner.updates[row]),
                "train/lr": learner.row_lr(row),
            }
            if row_updates[row]:
                metrics.update({"train/loss": loss, "train/q_mean": q})
                metrics.update({f"train/{name}": values[row] for name, values in extras.items()})
            self.tracker.log_metrics(self.seeds[k], metrics, step=clock.agent(k))
        window.restart(env_step, now)

    def evaluate(self, agents: list[int], clock: Clock) -> None:
        state, settings = self.state, self.eval_settings
        if not agents:
            return
        returns = self.play(agents, settings.episodes)
        threshold = state.components.spec.solved_score
        stop_at = threshold if self.stop_score is None else self.stop_score
        for k, ret in returns.items():
            metrics = {"eval/return_mean": ret.mean(), "eval/return_std": ret.std()}
            self.tracker.log_metrics(self.seeds[k], metrics, clock.agent(k))
            if not ret.size:
                continue
            if settings.keep_best:
                self.lifecycle.keep_if_best(k, float(ret.mean()), clock.agent(k))
            if ret.mean() >= threshold and not state.solve.reached(k):  # its time to solve
                state.solve.record(k, clock.agent(k), state.agent_elapsed_s(k), float(state.cpu.core_s[k]))
            if self.stop_when_solved and ret.mean() >= stop_at and self.confirmed(k, stop_at, clock):
                self.say_above_bar(
                    f"seed {self.seeds[k]}: stops at env step {clock.agent(k):,}: periodic greedy eval "
                    f"{ret.mean():.1f} >= {stop_at:g} (budget.stop_when_solved{self.confirmation(k)}); "
                    "its final evaluation follows"
                )
                self.lifecycle.finish(k)  # its final evaluation, on fresh episodes, says solved

    def play(self, agents: list[int], episodes: int) -> dict[int, np.ndarray]:
        """Greedy episodes of ``agents`` (at the eval epsilon), told to the observers and charged to the
        agents' cost."""
        state = self.state
        self.lifecycle.phases.evaluation_start(agents)
        returns = state.components.evaluator.run(
            state.components.learner,
            agents,
            state.population.rows(agents),
            episodes,
            self.eval_settings.epsilon,
        )
        self.lifecycle.phases.evaluation_end(returns)
        state.cpu.charge(state.population.active)  # the evaluation is the agents' cost
        return returns

    def confirmed(self, k: int, stop_at: float, clock: Clock) -> bool:
        """Whether agent k's policy, at the bar in a periodic evaluation, reaches it again over
        ``budget.confirm_episodes`` fresh episodes (logged as ``eval/confirm_mean``); always, with none."""
        if not self.confirm_episodes:
            return True
        mean = float(self.play([k], self.confirm_episodes)[k].mean())
        self.tracker.log_metrics(self.seeds[k], {"eval/confirm_mean": mean}, clock.agent(k))
        self.last_confirm[k] = mean
        if mean < stop_at:
            self.say_above_bar(
                f"seed {self.seeds[k]}: at the bar at env step {clock.agent(k):,}, not confirmed: "
                f"{mean:.1f} < {stop_at:g} over {self.confirm_episodes} fresh episodes "
                "(budget.confirm_episodes); it trains on"
            )
        return mean >= stop_at

    def confirmation(self, k: int) -> str:
        if not self.confirm_episodes:
            return ""
        return f", confirmed: {self.last_confirm[k]:.1f} over {self.confirm_episodes} fresh episodes"

    def progress(self, schedule: list[float]) -> None:
        """The progress bar, redrawn at most twice a second (and once at the end)."""
        if not self.show_progress:
            return
        state, now = self.state, time.perf_counter()
        if now - self.last_bar <= 0.5 and state.population.active.any():
            return
        self.last_bar = now
        recent = [h[-1].episode_return for h in state.episodes.history if h]
        done = state.episodes.done * (state.population.entered_at >= 0)  # a queued agent's env only idles
        if self.max_episodes:
            done = np.minimum(done, self.max_episodes)
        self.bar.n = int(done.sum()) if self.bar_counts_episodes else state.env_step
        ret = f"{np.mean(recent):.1f}" if recent else "-"
        sps = state.env_step / max(state.elapsed_s, 1e-9)
        shown_as = state.components.exploration.shown_as
        self.bar.set_description_str(
            f"{self.name} ret {ret} ep {int(done.mean())} {shown_as} {np.mean(schedule):.3f} {sps:,.0f} sps",
            refresh=False,
        )
        self.bar.refresh()

    def say_above_bar(self, message: str) -> None:
        """A line while the bar runs (written above it, the bar redrawn below), and in the job's log."""
        if self.show_progress:
            self.bar.write(message, file=sys.stdout)
        else:
            print(message, flush=True)
        note(message)

    def close(self) -> None:
        """Every agent is done: the bar ends at what the job ran (agents that stopped on solving leave
        steps of their budget unrun, said in their own lines), not frozen part-way with time left."""
        if self.show_progress and self.bar.total and self.bar.n < self.bar.total:
            self.bar.total = self.bar.n
            self.bar.refresh()
        self.bar.close()
