"""How a step's data is learned from: one collector per shape of collection, each owning its schedule
(when a learning phase comes, what its batches hold) and its keys.

Interface:
- ``Collector``: the base. Before anything is built (the config's checks, through the store class the
  replay group names: ``collection.collector_of``): ``SMOKE`` (what ``smoke=true`` sets),
  ``check_settings(top, replay)`` (the ``agent.*`` keys it reads are checked, those it does not read
  are refused by name), ``pilot_schedule(settings)`` (what a pilot of a few seconds changes so that it
  learns, and when the real job's learning starts), ``schedule(store, agent)`` (``clocks.Updates``:
  when learning phases come, what each holds). Built over the store and its learner
  (``build.build_components``, which refuses a learner that does not learn from this shape:
  ``check_learner``): ``updates`` (its schedule) and ``learn(clock, window, phases)``, the iteration's
  learning phase if one is due.
- ``ReplayCollector``: a replay memory's (``replay.ReplayMemory``): ``agent.*``'s schedule, batches
  sampled from the memory.
- ``RolloutCollector``: a rollout store's (``rollout.RolloutStore``): a phase per full rollout, its
  targets from the learner's ``rollout_targets``, then epochs of minibatches over it.

A store class says which collector learns from it (its class attribute ``collector``), so the choice is
the replay group's type, never its option's name. The loop calls ``learn`` once per iteration and does
not know which collector it holds; the collector tells each gradient update to the loop's observers
(``observers.Phases``) and adds its statistics to the logging window.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Protocol

import numpy as np
import torch

from dqnrepro.clocks import Clock, Rows, Updates
from dqnrepro.config.schema import AgentSettings, TopLevel
from dqnrepro.errors import ConfigError


class UpdatesSeen(Protocol):
    """Where a collector's updates go: the loop's observers (``observers.Phases``) ..."""

    def update_start(self) -> None: ...

    def update_end(self, stats: Any) -> None: ...


class StatsWindow(Protocol):
    """... and the logging window (``state.LogWindow``)."""

    def add(self, stats: Any, rows: np.ndarray | None = None) -> None: ...


class Collector:
    """The shape of collection a store class declares (``collector``): its keys and its schedule."""

    SMOKE: ClassVar[dict[str, Any]] = {}  # smoke=true's settings of this shape (config.SMOKE_SETTINGS too)

    def __init__(self, store: Any, learner: Any, agent: AgentSettings) -> None:
        self.check_learner(store, learner)
        self.store, self.learner = store, learner
        self.updates = self.schedule(store, agent)  # when learning phases come, what each holds

    @classmethod
    def schedule(cls, store: Any, agent: AgentSettings) -> Updates:
        """When learning phases come and what each holds (the lr schedule over the budget asks first)."""
        raise NotImplementedError

    @classmethod
    def check_learner(cls, store: Any, learner: Any) -> None:
        """Refuse a learner that does not learn from this shape of collection."""

    @classmethod
    def check_settings(cls, top: TopLevel, replay: Mapping[str, Any]) -> None:
        """Refuse what cannot work with this shape of collection, by key (before anything is built)."""

    @classmethod
    def pilot_schedule(cls, settings: TopLevel) -> tuple[list[str], int]:
        """The overrides under which a pilot of a few seconds sees learning phases, and the env step at
        which the real job's learning starts."""
        raise NotImplementedError

    def learn(self, clock: Clock, window: StatsWindow, phases: UpdatesSeen) -> None:
        raise NotImplementedError


class ReplayCollector(Collector):
    """A replay memory, learned from on ``agent.*``'s schedule: every ``agent.train_every`` env steps of
    an agent (its E envs summed: due when the count crosses a multiple), once it has taken
    ``agent.learning_starts``, ``agent.gradient_steps`` updates of ``agent.batch_size`` transitions
    sampled from its replay row; each on the agent's own clock (rows whose agent is not due, or whose
    row holds less than a batch, sit the update out)."""

    # smoke=true: 5 single updates of 32 from env step 295, a 2,000-transition replay
    SMOKE: ClassVar[dict[str, Any]] = {
        "replay.capacity": 2_000,
        "agent.learning_starts": 295,
        "agent.batch_size": 32,
        "agent.train_every": 1,
        "agent.gradient_steps": 1,
    }

    @classmethod
    def schedule(cls, store: Any, agent: AgentSettings) -> Updates:
        return Updates(agent.train_every, agent.learning_starts, agent.batch_size, agent.gradient_steps)

    @classmethod
    def check_learner(cls, store: Any, learner: Any) -> None:
        if callable(getattr(learner, "rollout_targets", None)):
            raise ConfigError(
                f"learner {type(learner).__name__} learns over rollouts, not from {type(store).__name__}: "
                "choose replay=rollout"
            )

    @classmethod
    def check_settings(cls, top: TopLevel, replay: Mapping[str, Any]) -> None:
        b, a = top.budget, top.agent
        if b.env_steps is not None and b.episodes is None and a.learning_starts > b.env_steps:
            raise ConfigError(
                f"agent.learning_starts ({a.learning_starts}) is beyond budget.env_steps ({b.env_steps}): "
                "the agents would never learn; lower agent.learning_starts or raise budget.env_steps"
            )
        capacity = replay.get("capacity")
        if capacity is not None and a.batch_size > capacity:
            raise ConfigError(
                f"replay.capacity ({capacity}) is smaller than agent.batch_size ({a.batch_size}): "
                "raise replay.capacity or lower agent.batch_size"
            )

    @classmethod
    def pilot_schedule(cls, settings: TopLevel) -> tuple[list[str], int]:
        """Learning from the first full batch (a few seconds see updates too)."""
        agent = settings.agent
        return [f"agent.learning_starts={agent.batch_size}"], agent.learning_starts

    def learn(self, clock: Clock, window: StatsWindow, phases: UpdatesSeen) -> None:
        replay, learner, updates = self.store, self.learner, self.updates
        due = clock.due(updates.every) & clock.reached(updates.starts)
        if not due:
            return
        due &= Rows.where(replay.row_sizes() >= updates.batch_size)
        if not due:
            return
        rows = due.index  # None: every row
        for _ in range(updates.steps):
            phases.update_start()
            batch = replay.sample(updates.batch_size, rows)
            stats = learner.update(batch, rows)
            replay.update_priorities(batch, stats.priority, rows)  # prioritized replay only
            phases.update_end(stats)
            window.add(stats, rows)


# the agent.* keys a replay memory's schedule reads and a rollout's does not
REPLAY_SCHEDULE_KEYS = ("batch_size", "learning_starts", "train_every", "gradient_steps")


class RolloutCollector(Collector):
    """A rollout store, learned from once per full rollout (``replay.num_steps`` steps of each of an
    agent's E envs): the rollout's regression targets from the learner (``rollout_targets``: PQN's
    Q(lambda) returns, from the network as it is before the phase's first update), then
    ``replay.update_epochs`` passes over it, each a fresh permutation of its T x E transitions per agent
    (from the agent's own ``replay`` stream) cut into ``replay.num_minibatches`` minibatches, each
    carrying its transitions' targets (``Batch.target``); then the next rollout begins. It reads none
    of ``agent.*``'s schedule keys and refuses them, and every row learns at once."""

    SMOKE: ClassVar[dict[str, Any]] = {"replay.num_steps": 1}  # a rollout of one step per env

    @classmethod
    def schedule(cls, store: Any, agent: AgentSettings) -> Updates:
        """A phase per full rollout (T steps of E envs), from the first one on."""
        phase = store.update_epochs * store.num_minibatches
        return Updates(store.capacity, 0, store.capacity // store.num_minibatches, phase)

    @classmethod
    def check_learner(cls, store: Any, learner: Any) -> None:
        if not callable(getattr(learner, "rollout_targets", None)):
            raise ConfigError(
                f"replay=rollout keeps only the last rollout, which learner {type(learner).__name__} does "
                "not learn from: choose learner=pqn, or a replay memory (e.g. replay=uniform)"
            )

    @classmethod
    def check_settings(cls, top: TopLevel, replay: Mapping[str, Any]) -> None:
        """``agent.*``'s schedule keys are refused (at their defaults they are unused), and so is refilling
        (the rows of a rollout fill in lockstep)."""
        defaults = type(top.agent)()
        changed = [k for k in REPLAY_SCHEDULE_KEYS if getattr(top.agent, k) != getattr(defaults, k)]
        if changed:
            given = ", ".join(f"agent.{k}={getattr(top.agent, k)}" for k in changed)
            raise ConfigError(
                f"{given}: replay=rollout learns once per full rollout, in minibatches of its own "
                "(replay.num_steps, replay.update_epochs, replay.num_minibatches); leave "
                f"{', '.join('agent.' + k for k in changed)} at the default"
            )
        if top.rows < top.num_seeds:
            raise ConfigError(
                f"population_size ({top.population_size}) < num_seeds ({top.num_seeds}): replay=rollout "
                "fills every row's rollout in lockstep and cannot hand a row to a new agent mid-rollout; "
                "leave population_size at null (all seeds at once) or launch the seeds as separate jobs"
            )

    @classmethod
    def pilot_schedule(cls, settings: TopLevel) -> tuple[list[str], int]:
        """Nothing to change: a rollout learns from its first full one."""
        return [], 0

    def learn(self, clock: Clock, window: StatsWindow, phases: UpdatesSeen) -> None:
        store, learner = self.store, self.learner
        values = learner.take_acting_values()  # this step's acting values: the last step's next states'
        if values is not None:
            store.note_acting_values(values)
        if not clock.due(self.updates.every):  # the rollout is full
            return
        acted = store.acting_values() if values is not None else None
        rollout = store.rollout()
        targets: torch.Tensor = (  # [K, T, E]
            learner.rollout_targets(rollout) if acted is None else learner.rollout_targets(rollout, acted)
        )
        targets = targets.reshape(store.num_agents, -1)
        for _ in range(store.update_epochs):
            order = store.permutation()  # [K, T * E]: each agent's own
            for index in order.split(self.updates.batch_size, dim=1):
                phases.update_start()
                stats = learner.update(store.minibatch(index, targets))
                phases.update_end(stats)
                window.add(stats)
        store.clear()  # the next rollout begins
