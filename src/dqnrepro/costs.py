"""What an agent costs: its share of the job's CPU time, and when it first solved its task.

``CpuShare.charge(active)`` splits the CPU seconds the job used since the last charge (this process's,
``time.process_time``, and its MLflow process's) evenly among the agents active over that stretch; the
loop charges before every change of who is active and at every evaluation, so an agent pays for the
iterations it trained in and for its own evaluations' share. A refilled agent starts at zero.

``SolveTimes`` keeps, per agent, the first periodic greedy evaluation that reached the env's
``solved_score`` (Gymnasium's ``reward_threshold``): the agent's env steps, wall seconds and core
seconds at that moment, the evaluation included.

``solve_cost(agents)`` is the objective ``unsolved_then_core_s``: seeds unsolved first, then core
seconds per solved seed, from the finished agents' summaries.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch

from dqnrepro.fast import tracker_process


def job_cpu_seconds() -> float:
    """This process's CPU seconds and its MLflow process's (if it has one)."""
    return time.process_time() + tracker_process.cpu_seconds()


class CpuShare:
    def __init__(self, num_agents: int, cpu_seconds: Callable[[], float] = job_cpu_seconds) -> None:
        self.cpu_seconds = cpu_seconds
        self.core_s = np.zeros(num_agents)  # per agent, its core seconds so far
        self._last = cpu_seconds()

    def charge(self, active: np.ndarray) -> None:
        """The CPU time since the last charge, split among the ``active`` agents ``[K]`` (bool)."""
        now = self.cpu_seconds()
        spent, self._last = now - self._last, now
        count = int(active.sum())
        if count:
            self.core_s[active] += spent / count

    def start(self, agent: int) -> None:
        self.core_s[agent] = 0.0

    def state_dict(self) -> dict:
        return {"core_s": torch.from_numpy(self.core_s.copy())}

    def load_state_dict(self, state: dict) -> None:
        self.core_s[:] = state["core_s"].numpy()
        self._last = self.cpu_seconds()  # the time before the resume was charged by the stopped job


@dataclass
class SolveTimes:
    """Per agent, its first periodic evaluation at or above the threshold (-1 / NaN: none yet)."""

    env_steps: np.ndarray  # [K] int64
    wall_s: np.ndarray  # [K]
    core_s: np.ndarray  # [K]

    @classmethod
    def empty(cls, num_agents: int) -> SolveTimes:
        return cls(
            np.full(num_agents, -1, dtype=np.int64), np.full(num_agents, np.nan), np.full(num_agents, np.nan)
        )

    def reached(self, agent: int) -> bool:
        return bool(self.env_steps[agent] >= 0)

    def record(self, agent: int, env_steps: int, wall_s: float, core_s: float) -> None:
        self.env_steps[agent], self.wall_s[agent], self.core_s[agent] = env_steps, wall_s, core_s

    def start(self, agent: int) -> None:
        self.record(agent, -1, np.nan, np.nan)

    def state_dict(self) -> dict:
        return {
            "env_steps": torch.from_numpy(self.env_steps.copy()),
            "wall_s": torch.from_numpy(self.wall_s.copy()),
            "core_s": torch.from_numpy(self.core_s.copy()),
        }

    def load_state_dict(self, state: dict) -> None:
        self.env_steps[:] = state["env_steps"].numpy()
        self.wall_s[:] = state["wall_s"].numpy()
        self.core_s[:] = state["core_s"].numpy()


class Finished(Protocol):
    """A finished agent as the objective reads it (``state.AgentResult``): its summary metrics."""

    summary: dict[str, float]


SOLVE_COST_SCALE = 10_000.0  # core seconds per solved seed are read as a fraction of this


def solved_count(agents: Sequence[Finished]) -> int:
    """Agents whose final greedy evaluation reached the env's solved score."""
    return sum(bool(a.summary.get("solved", 0.0)) for a in agents)


def solve_cost(agents: Sequence[Finished], failed: int = 0) -> float:
    """Seeds solved first, then core seconds, as one number to minimise: the count of seeds not solved
    (a final greedy evaluation below the env's solved score, or a diverged agent) plus the core seconds
    per solved seed (every agent's, its evaluations included, over the solved count) / 10^4, capped
    just under 1. So 2.0153 reads "two seeds unsolved, 153 core-s per solved seed", and any setting
    that solves one more seed ranks above every setting that does not, whatever their costs."""
    solved = solved_count(agents)
    unsolved = len(agents) + failed - solved
    core_s = sum(float(a.summary.get("core_s", 0.0)) for a in agents)
    per_solved = core_s / solved if solved else SOLVE_COST_SCALE
    return unsolved + min(per_solved, SOLVE_COST_SCALE - 1.0) / SOLVE_COST_SCALE
