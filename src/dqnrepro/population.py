"""The population: which of a job's agents are still training, and which row of the learner each holds.

Agents are positions in the job's seed list (agent k trains seed ``seeds[k]``): every env, evaluation
env and exploration stream of the job stays indexed by agent. The learner, the replay and the logging
window hold only the live agents, in the order of ``live`` (agent ``live[r]`` sits in row r), so an
agent that finished costs no compute while the others go on. Dropping agents has one code path, used
by the loop and by a resume alike.

An agent is *active* while it is within its budget (it learns and logs); it stays *live* (holding its
row) until the end of the env step in which it finished or failed, when ``drop_retired`` gives up its
row.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
import torch

from dqnrepro.exploration import epsilon_greedy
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
    ) -> None:
        self.seeds = list(seeds)
        self.explore_rngs = list(explore_rngs)  # by agent
        self.n_actions = n_actions
        self.device = device
        self.active = np.ones(len(self.seeds), dtype=bool)  # within budget: learns and logs
        self._set_live(np.arange(len(self.seeds)))

    @property
    def size(self) -> int:
        """K, the job's number of agents (live or not)."""
        return len(self.seeds)

    @property
    def all_live(self) -> bool:
        return self.live.size == self.size

    def _set_live(self, agents: np.ndarray) -> None:
        self.live = agents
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

    def live_part(self, values: np.ndarray) -> np.ndarray:
        """The rows of a per-agent array ``[K, ...]`` that belong to live agents, in row order."""
        return values if self.all_live else values[self.live]

    def act(self, learner: PopulationLearner, obs: np.ndarray, epsilon: float) -> np.ndarray:
        """Epsilon-greedy actions ``[K]`` on the online network, each live agent with its own stream;
        the envs of agents that left the population idle along with action 0."""
        net_obs = self.live_part(obs)
        greedy = learner.behaviour_actions(torch.as_tensor(net_obs, device=self.device)).cpu().numpy()
        actions = epsilon_greedy(greedy, epsilon, self.n_actions, self._live_rngs)
        if self.all_live:
            return actions
        every = np.zeros(self.size, dtype=actions.dtype)
        every[self.live] = actions
        return every

    def retire(self, agent: int) -> None:
        """Agent ``agent`` finished or failed: it stops learning and logging now, its row goes at the
        step's end (``drop_retired``)."""
        self.active[agent] = False

    def drop_retired(self, holders: Sequence[HoldsRows]) -> None:
        """Give up the rows of agents that retired, if any agent is still active."""
        if self.active.any() and self.active.sum() < self.live.size:
            self.keep_live(np.flatnonzero(self.active), holders)

    def keep_live(self, agents: np.ndarray, holders: Sequence[HoldsRows]) -> None:
        """Keep the rows of ``agents`` (a subset of the live ones, in agent order) and drop the rest."""
        if agents.size == self.live.size:
            return
        keep = np.array(self.rows(agents.tolist()))
        for holder in holders:
            holder.keep_agents(keep)
        self._set_live(agents)

    def state_dict(self) -> dict:
        return {"active": torch.from_numpy(self.active.copy()), "live": torch.from_numpy(self.live.copy())}

    def load_state_dict(self, state: dict, holders: Sequence[HoldsRows]) -> None:
        """Back to a checkpoint's population: the holders, still full-sized, lose the rows of agents
        that had left it (call before loading the holders' own state)."""
        self.active[:] = state["active"].numpy()
        self.keep_live(state["live"].numpy().copy(), holders)
