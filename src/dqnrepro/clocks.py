"""Each agent's own clock: the env steps it has taken, and the questions the loop asks of it.

Interface: ``Clock`` at one moment of the loop, made by ``Population.clock()``:
- ``due(period) -> Rows``: the rows whose agent's env steps reached a multiple of ``period`` in the last
  iteration (learning every ``train_every``, target updates, periodic evaluation);
- ``reached(n) -> Rows``: the rows whose agent has taken at least ``n`` env steps (``learning_starts``);
- ``any_agent_reached(n)``, ``agents_reached(n)``: the same by agent (the budget);
- ``row(r)``, ``agent(k)``: one row's or one agent's env steps; ``per_row(f)``: ``f`` at each row's;
- ``loop_due(period)``: the same as ``due`` on the loop's own env steps (the job's cadences).

With E envs per agent (``env.num_envs``) an iteration takes E env steps of each agent (``advanced``), so
a period is due when the count crosses a multiple of it, and a limit is reached at the first iteration
at or past it.

An agent's clock starts when it takes a row: in a job that does not refill (every agent began with the
loop) every clock is the loop's, so each question is one comparison of one number; a queued seed that
takes a row later counts from there (``population_size`` < ``num_seeds``). ``Rows`` says which rows a
question selected (every row, none, or some indices), so no caller branches on how the clocks differ.

``EpisodeEnds``: the episodes that ended in one loop iteration, per agent (episode-period target
updates ask it whether a multiple of their period ended). ``Updates``: when learning phases come (the
``agent.*`` keys for a replay, a rollout store's own for a rollout) and what each holds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple, TypeVar

import numpy as np

T = TypeVar("T")


class Rows:
    """Some rows of the population: every row (``index`` None), none, or the rows in ``index``."""

    __slots__ = ("index", "_any")

    def __init__(self, index: np.ndarray | None, any_row: bool = True) -> None:
        self.index, self._any = index, any_row

    @classmethod
    def where(cls, mask: np.ndarray) -> Rows:
        if mask.all():
            return EVERY_ROW
        return Rows(np.flatnonzero(mask), bool(mask.any()))

    def __bool__(self) -> bool:
        return self._any

    @property
    def every(self) -> bool:
        return self._any and self.index is None

    def __and__(self, other: Rows) -> Rows:
        if not (self and other):
            return NO_ROW
        if self.index is None:
            return other
        if other.index is None:
            return self
        both = np.intersect1d(self.index, other.index)
        return Rows(both, bool(both.size))

    def __repr__(self) -> str:
        if self.index is None:
            return "Rows(every)"
        return f"Rows({self.index.tolist() if self else []})"


EVERY_ROW = Rows(None)
NO_ROW = Rows(np.zeros(0, dtype=np.int64), any_row=False)


class Clock:
    """The env steps each live row's agent, and each agent, has taken at one moment of the loop.

    ``loop_step``: the loop's env steps (each agent's own while it began with the loop);
    ``entered_at[k]``: the loop step at which agent k took its row (-1: still queued); ``live[r]``: the
    agent in row r; ``rows_agree``: every live row's agent took its row at the same loop step;
    ``agents_agree``: no agent took its row after the loop began (every clock is the loop's);
    ``advanced``: the env steps each agent took in the iteration that led here.
    """

    __slots__ = (
        "loop_step",
        "advanced",
        "_entered_at",
        "_live",
        "_shared",
        "_agents_agree",
        "_rows",
        "_agents",
    )

    def __init__(
        self,
        loop_step: int,
        entered_at: np.ndarray,
        live: np.ndarray,
        rows_agree: bool,
        agents_agree: bool,
        advanced: int = 1,
    ) -> None:
        self.loop_step, self.advanced = loop_step, advanced
        self._entered_at, self._live, self._agents_agree = entered_at, live, agents_agree
        self._shared: int | None = None  # the one time of every row, while they agree
        if agents_agree or not live.size:
            self._shared = loop_step
        elif rows_agree:
            self._shared = loop_step - int(entered_at[live[0]])
        self._rows: np.ndarray | None = None
        self._agents: np.ndarray | None = None

    @classmethod
    def of_rows(cls, steps: Sequence[int]) -> Clock:
        """A clock whose row r's agent has taken ``steps[r]`` env steps (agent r sits in row r)."""
        own = np.asarray(steps, dtype=np.int64)
        loop_step = int(own.max())
        entered_at = loop_step - own
        return cls(
            loop_step, entered_at, np.arange(own.size), bool((own == own[0]).all()), not entered_at.any()
        )

    # --- by row
    def rows(self) -> np.ndarray:
        """``[rows]`` each live row's agent's env steps."""
        if self._rows is None:
            self._rows = self.loop_step - self._entered_at[self._live]
        return self._rows

    def row(self, r: int) -> int:
        return self._shared if self._shared is not None else int(self.rows()[r])

    def per_row(self, f: Callable[[int], T]) -> list[T]:
        """``f`` at each row's agent's env steps (computed once while the rows agree)."""
        if self._shared is not None:
            return [f(self._shared)] * self._live.size
        return [f(int(t)) for t in self.rows()]

    def due(self, period: int) -> Rows:
        """The rows whose agent's env steps reached a multiple of ``period`` in the last iteration."""
        if self._shared is not None:
            return EVERY_ROW if _crossed(self._shared, self.advanced, period) else NO_ROW
        return Rows.where(_crossed(self.rows(), self.advanced, period))

    def reached(self, n: int) -> Rows:
        """The rows whose agent has taken at least ``n`` env steps."""
        if self._shared is not None:
            return EVERY_ROW if self._shared >= n else NO_ROW
        return Rows.where(self.rows() >= n)

    def loop_due(self, period: int) -> bool:
        """The loop's env steps reached a multiple of ``period`` in the last iteration (the logging
        window, the checkpoint and divergence cadences, which are the job's, not an agent's)."""
        return bool(_crossed(self.loop_step, self.advanced, period))

    # --- by agent (position in the job's seed list)
    def agents(self) -> np.ndarray:
        """``[K]`` each agent's env steps since it took its row (a queued agent's: the loop's)."""
        if self._agents is None:
            self._agents = self.loop_step - np.maximum(self._entered_at, 0)
        return self._agents

    def agent(self, k: int) -> int:
        return self.loop_step if self._agents_agree else self.loop_step - max(int(self._entered_at[k]), 0)

    def any_agent_reached(self, n: int) -> bool:
        if self._agents_agree:
            return self.loop_step >= n
        return bool((self.agents() >= n).any())

    def agents_reached(self, n: int) -> np.ndarray:
        """``[K]`` whether each agent has taken at least ``n`` env steps."""
        return self.agents() >= n


def _crossed(steps: int | np.ndarray, advanced: int, period: int):  # -> bool | np.ndarray
    """A multiple of ``period`` lies in (steps - advanced, steps]: for one step at a time, steps % period
    == 0."""
    if advanced == 1:
        return steps % period == 0
    return steps // period > (steps - advanced) // period


class Updates(NamedTuple):
    """When learning phases come and what each holds: ``steps`` gradient updates of ``batch_size``
    transitions each, every ``every`` env steps of an agent (its E envs summed), from ``starts`` on."""

    every: int
    starts: int
    batch_size: int
    steps: int


class EpisodeEnds(NamedTuple):
    """The episodes that ended in one loop iteration, per agent: ``last[k]`` the index of agent k's last
    one (-1: none ended), ``ended[k]`` how many (up to its E envs)."""

    last: np.ndarray  # [K] int64
    ended: np.ndarray  # [K] int64: how many ended

    @classmethod
    def one_each(cls, last: Sequence[int]) -> EpisodeEnds:
        """At most one episode per agent: ``last[k]`` the index of the one that ended, or -1."""
        ends = np.asarray(last, dtype=np.int64)
        return cls(ends, (ends >= 0).astype(np.int64))

    def due(self, period: int) -> np.ndarray:
        """The agents one of whose ended episodes has an index that is a multiple of ``period``."""
        first = self.last - self.ended + 1
        return (self.ended > 0) & (self.last // period > (first - 1) // period)

    def live_part(self, agents: np.ndarray | None) -> EpisodeEnds:
        return self if agents is None else EpisodeEnds(self.last[agents], self.ended[agents])
