"""The loop's state: everything carried from one env step to the next, as one named object.

``LoopState`` is the carry of the loop (as in PureJaxRL and Stoix): the built components (whose own
``state_dict`` they keep), the population, the episode bookkeeping, the logging window, the current
observations, the env-step clock, and the agents' outcomes. Its one ``state_dict`` / ``load_state_dict``
pair is the population checkpoint minus the job's identity (config, study, run ids), which the
checkpointer adds; its keys are the checkpoint's keys since format 1, so older checkpoints resume.
Adding a piece of state means adding it here, in both methods, and nowhere else.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from dqnrepro.clocks import Clock, EpisodeEnds
from dqnrepro.costs import CpuShare, SolveTimes
from dqnrepro.envs import env_state, set_env_state
from dqnrepro.learners import UpdateStats
from dqnrepro.population import Population
from dqnrepro.seeding import global_rng_state, set_global_rng_state

if TYPE_CHECKING:
    from dqnrepro.build import Components


class EpisodeRecord(NamedTuple):
    """One finished episode of one agent, as ``episodes.csv`` and the summary read it."""

    episode: int  # 0-based index among the agent's episodes
    episode_return: float  # undiscounted, unclipped
    length: int  # env steps
    env_step: int  # the loop's env step at which it ended


EPISODE_COLUMNS = ["episode", "return", "length", "env_step"]  # episodes.csv


def episodes_csv(records: list[EpisodeRecord]) -> str:
    """``episodes.csv``: a header and one line per episode, as pandas' ``to_csv`` writes them (integers
    as integers, a return as the shortest text that reads back as the same float, NaN as an empty
    field), without pandas' import (~0.4 s of every job's start-up)."""
    lines = [",".join(EPISODE_COLUMNS)]
    for r in records:
        value = "" if r.episode_return != r.episode_return else repr(float(r.episode_return))
        lines.append(f"{r.episode},{value},{r.length},{r.env_step}")
    return "\n".join(lines) + "\n"


@dataclass
class Episodes:
    """Per agent: episodes finished and every record; per env (an agent's E envs, ``[K * E]``): the
    running episode's return and length."""

    done: np.ndarray  # [K] int64
    running_return: np.ndarray  # [K * E] float64
    running_length: np.ndarray  # [K * E] int64
    history: list[list[EpisodeRecord]]
    envs_per_agent: int = 1
    no_ends: EpisodeEnds = field(init=False, repr=False)  # what ``step`` returns when no episode ended

    def __post_init__(self) -> None:
        none = np.full(self.done.shape, -1, dtype=np.int64)
        self.no_ends = EpisodeEnds(none, np.zeros_like(none))

    @classmethod
    def empty(cls, num_agents: int, envs_per_agent: int = 1) -> Episodes:
        num_envs = num_agents * envs_per_agent
        return cls(
            np.zeros(num_agents, dtype=np.int64),
            np.zeros(num_envs),
            np.zeros(num_envs, dtype=np.int64),
            [[] for _ in range(num_agents)],
            envs_per_agent,
        )

    def step(
        self, reward: np.ndarray, done: np.ndarray, clock: Clock, active: np.ndarray
    ) -> tuple[EpisodeEnds, list[tuple[int, EpisodeRecord]]]:
        """Count one env step of every env (``[K * E]``). Returns which episodes ended, per agent, and
        the records of the active agents whose episode ended (an agent's envs in env order), each at
        its agent's own env steps (``clock``)."""
        self.running_return += reward
        self.running_length += 1
        if not done.any():
            return self.no_ends, []
        E = self.envs_per_agent
        per_agent = done.reshape(-1, E).sum(1) if E > 1 else done.astype(np.int64)
        ended = []
        for i in np.flatnonzero(done).tolist():
            k = i // E
            if not active[k]:
                continue
            index = len(self.history[k])  # an active agent's records are all its episodes
            record = EpisodeRecord(
                index, float(self.running_return[i]), int(self.running_length[i]), clock.agent(k)
            )
            self.history[k].append(record)
            ended.append((k, record))
        self.done += per_agent
        ends = EpisodeEnds(np.where(per_agent > 0, self.done - 1, -1), per_agent)
        self.running_return[done], self.running_length[done] = 0.0, 0
        return ends, ended

    def start(self, agent: int) -> None:
        """``agent`` takes a row: no episodes yet (its envs idled while it waited)."""
        envs = slice(agent * self.envs_per_agent, (agent + 1) * self.envs_per_agent)
        self.done[agent], self.running_return[envs], self.running_length[envs] = 0, 0.0, 0
        self.history[agent] = []

    def returns(self, agent: int) -> np.ndarray:
        return np.array([r.episode_return for r in self.history[agent]])


@dataclass
class LogWindow:
    """Training statistics of the live rows, summed on the device since the last logging window and
    read once per window (one host sync)."""

    loss_sum: torch.Tensor  # [rows]
    q_sum: torch.Tensor  # [rows]
    updates: int = 0
    start_step: int = 0
    started: float = field(default_factory=time.perf_counter)
    extra_sum: dict[str, torch.Tensor] = field(default_factory=dict)  # a learner's own statistics, [rows]
    # per row, the window's updates it sat out (its agent not learning yet); None: every row learned in each
    missed: np.ndarray | None = None

    @classmethod
    def empty(cls, rows: int, device: torch.device) -> LogWindow:
        return cls(torch.zeros(rows, device=device), torch.zeros(rows, device=device))

    def add(self, stats: UpdateStats, rows: np.ndarray | None = None) -> None:
        """An update's statistics, of every row or only of ``rows`` (the others learned nothing)."""
        if rows is not None:
            self._add_rows(stats, rows)
            return
        self.loss_sum += stats.loss
        self.q_sum += stats.q_mean
        for name, value in stats.extra.items():
            if name in self.extra_sum:
                self.extra_sum[name] += value
            else:
                self.extra_sum[name] = value.clone()
        self.updates += 1

    def _add_rows(self, stats: UpdateStats, rows: np.ndarray) -> None:
        learned = torch.zeros(self.loss_sum.shape[0], dtype=torch.bool, device=self.loss_sum.device)
        learned[torch.as_tensor(rows, device=learned.device)] = True
        zero = torch.zeros((), device=learned.device)
        self.loss_sum += torch.where(learned, stats.loss, zero)
        self.q_sum += torch.where(learned, stats.q_mean, zero)
        for name, value in stats.extra.items():
            kept = torch.where(learned, value, zero)
            self.extra_sum[name] = self.extra_sum[name] + kept if name in self.extra_sum else kept
        if self.missed is None:
            self.missed = np.zeros(self.loss_sum.shape[0], dtype=np.int64)
        self.missed[~learned.cpu().numpy()] += 1
        self.updates += 1

    def row_updates(self) -> np.ndarray:
        """Per row, the updates its agent made in this window."""
        every = np.full(self.loss_sum.shape[0], self.updates, dtype=np.int64)
        return every - self.missed if self.missed is not None else every

    def _divisor(self) -> float | torch.Tensor:
        if self.missed is None:
            return max(self.updates, 1)
        counts = np.maximum(self.updates - self.missed, 1)
        return torch.as_tensor(counts, dtype=self.loss_sum.dtype, device=self.loss_sum.device)

    def extra_means(self) -> dict[str, list[float]]:
        n = self._divisor()
        return {name: (total / n).tolist() for name, total in self.extra_sum.items()}

    def means(self) -> tuple[list[float], list[float]]:
        """Per row: the window's mean loss and mean Q(s, a)."""
        n = self._divisor()
        return (self.loss_sum / n).tolist(), (self.q_sum / n).tolist()

    def restart(self, env_step: int, now: float) -> None:
        self.loss_sum.zero_()
        self.q_sum.zero_()
        for total in self.extra_sum.values():
            total.zero_()
        self.updates, self.started, self.start_step = 0, now, env_step
        self.missed = None

    def keep_agents(self, rows: np.ndarray) -> None:
        index = torch.as_tensor(rows, device=self.loss_sum.device)
        self.loss_sum, self.q_sum = self.loss_sum[index], self.q_sum[index]
        self.extra_sum = {name: total[index] for name, total in self.extra_sum.items()}
        if self.missed is not None:
            self.missed = self.missed[rows]

    def reset_row(self, row: int) -> None:
        """A new agent's row: it learned nothing in this window yet."""
        self.loss_sum[row], self.q_sum[row] = 0.0, 0.0
        for total in self.extra_sum.values():
            total[row] = 0.0
        if self.missed is None:
            self.missed = np.zeros(self.loss_sum.shape[0], dtype=np.int64)
        self.missed[row] = self.updates


@dataclass
class AgentResult:
    """An agent that finished its budget: its final evaluation, summary and files."""

    seed: int
    run_id: str
    final_eval_mean: float
    final_eval_std: float
    summary: dict[str, float]
    checkpoint: Path
    episode_returns: np.ndarray

    def state_dict(self) -> dict:
        return {
            "seed": self.seed,
            "run_id": self.run_id,
            "final_eval_mean": self.final_eval_mean,
            "final_eval_std": self.final_eval_std,
            "summary": dict(self.summary),
            "checkpoint": str(self.checkpoint),
            "episode_returns": torch.from_numpy(np.asarray(self.episode_returns, dtype=np.float64)),
        }

    @classmethod
    def from_state(cls, state: dict) -> AgentResult:
        return cls(
            int(state["seed"]),
            str(state["run_id"]),
            float(state["final_eval_mean"]),
            float(state["final_eval_std"]),
            {k: float(v) for k, v in state["summary"].items()},
            Path(state["checkpoint"]),
            state["episode_returns"].numpy(),
        )


@dataclass
class LoopState:
    """The loop's carry. Agents are indexed by position (k); outcomes are keyed by seed."""

    components: Components
    population: Population
    episodes: Episodes
    window: LogWindow
    obs: np.ndarray
    env_step: int = 0
    started: float = field(default_factory=time.perf_counter)  # wall clock, less any time before a resume
    results: dict[int, AgentResult] = field(default_factory=dict)  # seed -> result, agents that finished
    failures: dict[int, str] = field(default_factory=dict)  # seed -> why its agent stopped
    # per agent, the job's elapsed seconds when it took its row (a refilling population's wall times)
    entered_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cpu: CpuShare = field(default_factory=lambda: CpuShare(0))  # each agent's core seconds
    solve: SolveTimes = field(default_factory=lambda: SolveTimes.empty(0))  # when each first solved

    @property
    def elapsed_s(self) -> float:
        return time.perf_counter() - self.started

    def agent_elapsed_s(self, agent: int) -> float:
        """Seconds since ``agent`` took its row."""
        entered = float(self.entered_s[agent]) if self.entered_s.size else 0.0
        return self.elapsed_s - entered

    def clock(self) -> Clock:
        """Each row's and each agent's own env steps now."""
        return self.population.clock(self.env_step)

    def holders(self) -> list:
        """Everything with one row per live agent."""
        return [self.components.learner, self.components.replay, self.window]

    def state_dict(self) -> dict:
        c, pop, ep, seeds = self.components, self.population, self.episodes, self.population.seeds
        return {
            "env_step": self.env_step,
            "elapsed_s": self.elapsed_s,
            **pop.state_dict(),  # active, live
            "episodes_done": torch.from_numpy(ep.done.copy()),
            "episode_return": torch.from_numpy(ep.running_return.copy()),
            "episode_length": torch.from_numpy(ep.running_length.copy()),
            "history": [torch.tensor(h, dtype=torch.float64).reshape(-1, 4) for h in ep.history],
            "loss_sum": self.window.loss_sum.cpu(),
            "q_sum": self.window.q_sum.cpu(),
            "window_updates": self.window.updates,
            "window_step": self.window.start_step,
            **(
                {"window_missed": torch.from_numpy(self.window.missed.copy())}
                if self.window.missed is not None
                else {}
            ),
            **({"entered_s": torch.from_numpy(self.entered_s.copy())} if pop.refills else {}),
            **(
                {"window_extra": {k: v.cpu() for k, v in self.window.extra_sum.items()}}
                if self.window.extra_sum
                else {}
            ),
            "results": {seeds.index(s): r.state_dict() for s, r in self.results.items()},  # by agent
            "failures": dict(self.failures),
            "failed_agents": [k for k, s in enumerate(seeds) if s in self.failures],
            "obs": torch.from_numpy(np.array(self.obs)),
            "learner": c.learner.state_dict(),
            "replay": c.replay.state_dict(),
            "exploration_rngs": [g.bit_generator.state for g in pop.explore_rngs],
            "envs": [env_state(e) for e in c.envs.envs],  # type: ignore[attr-defined]
            "evaluator": c.evaluator.state_dict(),
            "rng": global_rng_state(c.device),
            "cpu_share": self.cpu.state_dict(),
            "solve_times": self.solve.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        c, ep, seeds = self.components, self.episodes, self.population.seeds
        self.env_step = int(state["env_step"])
        self.started = time.perf_counter() - float(state["elapsed_s"])
        self.population.load_state_dict(state, self.holders())
        ep.done[:] = state["episodes_done"].numpy()
        ep.running_return[:] = state["episode_return"].numpy()
        ep.running_length[:] = state["episode_length"].numpy()
        ep.history = [
            [EpisodeRecord(int(e), float(r), int(n), int(t)) for e, r, n, t in h.tolist()]
            for h in state["history"]
        ]
        self.window.loss_sum = state["loss_sum"].to(c.device)
        self.window.q_sum = state["q_sum"].to(c.device)
        self.window.updates, self.window.start_step = int(state["window_updates"]), int(state["window_step"])
        self.window.extra_sum = {k: v.to(c.device) for k, v in state.get("window_extra", {}).items()}
        self.window.missed = state["window_missed"].numpy().copy() if "window_missed" in state else None
        if "entered_s" in state:
            self.entered_s = state["entered_s"].numpy().copy()
        self.results = {seeds[int(k)]: AgentResult.from_state(v) for k, v in state["results"].items()}
        self.failures = {int(s): str(reason) for s, reason in state["failures"].items()}
        c.learner.load_state_dict(state["learner"])
        c.replay.load_state_dict(state["replay"])
        for g, saved in zip(self.population.explore_rngs, state["exploration_rngs"], strict=True):
            g.bit_generator.state = saved
        for env, saved in zip(c.envs.envs, state["envs"], strict=True):  # type: ignore[attr-defined]
            set_env_state(env, saved)
        c.evaluator.load_state_dict(state["evaluator"])
        self.obs = state["obs"].numpy().copy()
        set_global_rng_state(state["rng"])
        if "cpu_share" in state:  # (a checkpoint from before costs were kept: its agents start at zero)
            self.cpu.load_state_dict(state["cpu_share"])
            self.solve.load_state_dict(state["solve_times"])
