"""The population: which of a job's agents are still training, and which row of the learner each holds.

Agents are positions in the job's seed list (agent k trains seed ``seeds[k]``): every env, evaluation
env and exploration stream of the job stays indexed by agent. The learner, the replay and the logging
window hold only the live agents, in the order of ``live`` (agent ``live[r]`` sits in row r), so an
agent that finished costs no compute while the others go on. Dropping agents has one code path, used
by the loop and by a resume alike.

An agent is *active* while it is within its budget (it learns and logs); it stays *live* (holding its
row) until the end of the env step in which it finished or failed, when its row goes to the next
queued agent (``enter``) or, once the queue is empty, is given up (``drop_retired``).

A job may hold more seeds than rows (``population_size`` < ``num_seeds``): the first S agents take the
rows, the others wait in the queue, in seed order. A row handed to a queued agent starts it afresh, so
each agent keeps its own clock: ``clock(env_step)`` is a ``clocks.Clock``, the env steps each row's
agent and each agent has taken, which answers the loop's questions (is a period due, has an agent
reached N) whether or not the agents began together.

Each agent acts in E envs of its own (``env.num_envs``; 1 by default): per-env arrays are ``[K * E,
...]``, agent k's envs at ``k * E`` to ``k * E + E - 1``; each loop iteration takes E env steps of every
agent, so its clock advances by E (``Clock.advanced``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch

from dqnrepro.clocks import Clock
from dqnrepro.exploration import ActionRule
from dqnrepro.learners import PopulationLearner


class HoldsRows(Protocol):
    """Anything with one row per live agent (learner, replay, logging window)."""

    def keep_agents(self, rows: np.ndarray) -> None: ...


class Population:
    def __init__(
        self,
        seeds: Sequence[int],
        explore_rngs: Sequence[np.random.Generator],
        n_actions: int,
        device: torch.device,
        rows: int | None = None,
        envs_per_agent: int = 1,
    ) -> None:
        self.seeds = list(seeds)
        self.envs_per_agent = envs_per_agent  # E
        self.explore_rngs = list(explore_rngs)  # by agent
        self.n_actions = n_actions
        self.device = device
        self.num_rows = len(self.seeds) if rows is None else rows  # S, the rows trained at once
        self.active = np.zeros(len(self.seeds), dtype=bool)  # within budget: learns and logs
        self.active[: self.num_rows] = True
        # the loop's env step at which each agent took its row (-1: still queued)
        self.entered_at = np.full(len(self.seeds), -1, dtype=np.int64)
        self.entered_at[: self.num_rows] = 0
        self.lockstep = True  # every live agent took its row at the same env step
        self.began_together = True  # no agent took its row after the loop began
        self._set_live(np.arange(self.num_rows))

    @property
    def refills(self) -> bool:
        """The job holds more seeds than rows: rows are handed on, so each keeps its own clock."""
        return self.num_rows < len(self.seeds)

    def queued(self) -> list[int]:
        """The agents still waiting for a row, in the order they take one."""
        return np.flatnonzero(self.entered_at < 0).tolist()

    def clock(self, env_step: int) -> Clock:
        """Every row's and every agent's own env steps when the loop has taken ``env_step``."""
        return Clock(
            env_step, self.entered_at, self.live, self.lockstep, self.began_together, self.envs_per_agent
        )

    def enter(self, agent: int, row: int, env_step: int) -> None:
        """Queued ``agent`` takes ``row`` (whose agent retired) at the loop's ``env_step``; the row's
        holders are reset by the caller."""
        assert self.entered_at[agent] < 0 and not self.active[self.live[row]]
        live = self.live.copy()
        live[row] = agent
        self.entered_at = self.entered_at.copy()  # a clock already handed out keeps its moment
        self.entered_at[agent] = env_step
        self.active[agent] = True
        self._set_live(live)
        self._clocks_changed()

    def _clocks_changed(self) -> None:
        self.lockstep = bool((self.entered_at[self.live] == self.entered_at[self.live[0]]).all())
        self.began_together = not bool((self.entered_at > 0).any())

    @property
    def size(self) -> int:
        """K, the job's number of agents (live or not)."""
        return len(self.seeds)

    @property
    def all_live(self) -> bool:
        return self.live.size == self.size

    def _set_live(self, agents: np.ndarray) -> None:
        self.live = agents
        E = self.envs_per_agent
        self.live_envs = (agents[:, None] * E + np.arange(E)).reshape(-1)  # their envs, in row order
        self._row = {int(k): r for r, k in enumerate(agents)}
        self._live_rngs = [self.explore_rngs[k] for k in agents]

    def row(self, agent: int) -> int:
        return self._row[agent]

    def rows(self, agents: Sequence[int]) -> list[int]:
        return [self._row[k] for k in agents]

    def active_agents(self) -> list[int]:
        return np.flatnonzero(self.active).tolist()

    def seed_of(self, agent: int) -> int:
        return self.seeds[agent]

    def agent_of(self, seed: int) -> int:
        return self.seeds.index(seed)

    def live_envs_part(self, values: np.ndarray) -> np.ndarray:
        """The rows of a per-env array ``[K * E, ...]`` that belong to live agents' envs, in row order."""
        return values if self.all_live else values[self.live_envs]

    def envs_of(self, agent: int) -> range:
        """Agent ``agent``'s envs, as positions in a per-env array."""
        return range(agent * self.envs_per_agent, (agent + 1) * self.envs_per_agent)

    def act(
        self, learner: PopulationLearner, rule: ActionRule, obs: np.ndarray, values: list[float]
    ) -> np.ndarray:
        """The exploration rule's actions ``[K * E]`` from the online network's action values, one forward
        per live agent over its E observations, each agent with its own stream and its row's schedule
        value; action 0 for the others, whose envs do not step (``envs.step_only_active``)."""
        net_obs = self.live_envs_part(obs)
        net_obs = net_obs.reshape(self.live.size, self.envs_per_agent, *net_obs.shape[1:])
        q = learner.behaviour_q(torch.as_tensor(net_obs, device=self.device))
        actions = rule.select(q, values, self._live_rngs).reshape(-1)
        if self.all_live:
            return actions
        every = np.zeros(self.size * self.envs_per_agent, dtype=actions.dtype)
        every[self.live_envs] = actions
        return every

    def retire(self, agent: int) -> None:
        """Agent ``agent`` finished or failed: it stops learning and logging now, its row goes at the
        step's end (``drop_retired``)."""
        self.active[agent] = False

    def retired_rows(self) -> list[int]:
        """Rows whose agent retired during this env step."""
        return np.flatnonzero(~self.active[self.live]).tolist()

    def drop_retired(self, holders: Sequence[HoldsRows]) -> None:
        """Give up the rows of agents that retired, if any agent is still active."""
        if self.active.any() and self.active.sum() < self.live.size:
            self.keep_live(self.live[self.active[self.live]], holders)

    def keep_live(self, agents: np.ndarray, holders: Sequence[HoldsRows]) -> None:
        """Keep the rows of ``agents`` (a subset of the live ones, in row order) and drop the rest."""
        if agents.size == self.live.size:
            return
        keep = np.array(self.rows(agents.tolist()))
        for holder in holders:
            holder.keep_agents(keep)
        self._set_live(agents)

    def state_dict(self) -> dict:
        state = {"active": torch.from_numpy(self.active.copy()), "live": torch.from_numpy(self.live.copy())}
        if self.refills:
            state["entered_at"] = torch.from_numpy(self.entered_at.copy())
        return state

    def load_state_dict(self, state: dict, holders: Sequence[HoldsRows]) -> None:
        """Back to a checkpoint's population: the holders, still full-sized, lose the rows of agents
        that had left it (call before loading the holders' own state)."""
        self.active[:] = state["active"].numpy()
        live = state["live"].numpy().copy()
        if "entered_at" in state:  # a refilling population: its rows may hold any agents, in any order
            self.entered_at = state["entered_at"].numpy().copy()
            if live.size < self.live.size:
                self.keep_live(self.live[: live.size], holders)
            self._set_live(live)
            self._clocks_changed()
            return
        self.keep_live(live, holders)
