"""The loop's seam for observers: what the loop tells them of each phase, and what they may do.

Interface:
- ``LoopObserver``: an observer's base; every hook a no-op, an observer overrides the ones it wants.
- ``Phases(observers, state)``: the loop's side, made once per job: one call per phase boundary, handed
  to the observers that override that hook, in the order given (none: each call returns at once).
- ``TrackerHeartbeat(tracker)``: the tracker's flush on its own cadence, at the end of every iteration
  (the runs' lease heartbeat rides on the flush: ``tracking.Tracker``).

The contract. The phases, in the order of one loop iteration (``train.train_loop``):

1. ``on_env_step_start`` / ``on_env_step_end(done)``: around ``envs.step``, every env of every agent
   stepping once; ``done`` ``[K * E]`` bool: the episodes that ended (terminated or truncated).
2. ``on_update_start`` / ``on_update_end(stats)``: around each gradient update of the iteration's
   learning phase, if its collector had one due (``collectors``), the sampling of its batch and a
   replay's priorities included; ``stats``: the learner's ``UpdateStats``.
3. ``on_learning_end(clock)``: every iteration, after its learning phase and its target update.
4. ``on_evaluation_start(agents)`` / ``on_evaluation_end(returns)``: around each evaluation of some
   agents (periodic, and an agent's final one when it finishes), where it falls in the iteration;
   ``returns``: agent -> its episodes' returns.
5. ``on_checkpoint_start`` / ``on_checkpoint_end(path)``: around each population checkpoint (when due,
   and on a stop signal just before the loop leaves).
6. ``on_iteration_end(clock)``: the iteration's last call.

Every hook receives the loop state (``state.LoopState``) first, then the phase's values; ``clock`` is the
iteration's ``clocks.Clock``. An observer may READ all of these and keep state of its own (times,
counts); it changes nothing: it writes to no tensor or array it is handed, draws from no random stream
(numpy's, torch's, an agent's), calls no component (learner, replay, envs, evaluator), logs nothing and
replaces no method or attribute of anything. So a job trains, logs and checkpoints the same numbers with
any observers or none. It may send what was already logged (``TrackerHeartbeat``), and it may raise: the
loop then ends as it does on any error (``lifecycle.AgentLifecycle.abort``); a lost lease does so. The one
exception is test-only and says so: ``dqnrepro.testing.faults``, which a ``debug.*`` key puts in a job
to make an agent's weights NaN.

The cost with no observer on a hook is one call over an empty tuple; the tuples are made once.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from dqnrepro.clocks import Clock
from dqnrepro.learners import UpdateStats

if TYPE_CHECKING:
    from dqnrepro.state import LoopState


class LoopObserver:
    """An observer of the loop's phases (the module's contract); each hook a no-op until overridden."""

    def on_env_step_start(self, state: LoopState) -> None: ...

    def on_env_step_end(self, state: LoopState, done: np.ndarray) -> None: ...

    def on_update_start(self, state: LoopState) -> None: ...

    def on_update_end(self, state: LoopState, stats: UpdateStats) -> None: ...

    def on_learning_end(self, state: LoopState, clock: Clock) -> None: ...

    def on_evaluation_start(self, state: LoopState, agents: list[int]) -> None: ...

    def on_evaluation_end(self, state: LoopState, returns: dict[int, np.ndarray]) -> None: ...

    def on_checkpoint_start(self, state: LoopState) -> None: ...

    def on_checkpoint_end(self, state: LoopState, path: Path) -> None: ...

    def on_iteration_end(self, state: LoopState, clock: Clock) -> None: ...


def _overriding(observers: Sequence[LoopObserver], hook: str) -> tuple:
    """The bound ``hook`` of each observer whose class overrides it, in order."""
    default = getattr(LoopObserver, hook)
    return tuple(getattr(o, hook) for o in observers if getattr(type(o), hook, default) is not default)


class Phases:
    """The loop's calls to its observers, each hook's listeners resolved once (a tuple per hook)."""

    def __init__(self, observers: Sequence[LoopObserver], state: LoopState) -> None:
        self.state = state
        self.observers = tuple(observers)
        self._env_step_start = _overriding(observers, "on_env_step_start")
        self._env_step_end = _overriding(observers, "on_env_step_end")
        self._update_start = _overriding(observers, "on_update_start")
        self._update_end = _overriding(observers, "on_update_end")
        self._learning_end = _overriding(observers, "on_learning_end")
        self._evaluation_start = _overriding(observers, "on_evaluation_start")
        self._evaluation_end = _overriding(observers, "on_evaluation_end")
        self._checkpoint_start = _overriding(observers, "on_checkpoint_start")
        self._checkpoint_end = _overriding(observers, "on_checkpoint_end")
        self._iteration_end = _overriding(observers, "on_iteration_end")

    def env_step_start(self) -> None:
        for hook in self._env_step_start:
            hook(self.state)

    def env_step_end(self, done: np.ndarray) -> None:
        for hook in self._env_step_end:
            hook(self.state, done)

    def update_start(self) -> None:
        for hook in self._update_start:
            hook(self.state)

    def update_end(self, stats: UpdateStats) -> None:
        for hook in self._update_end:
            hook(self.state, stats)

    def learning_end(self, clock: Clock) -> None:
        for hook in self._learning_end:
            hook(self.state, clock)

    def evaluation_start(self, agents: list[int]) -> None:
        for hook in self._evaluation_start:
            hook(self.state, agents)

    def evaluation_end(self, returns: dict[int, np.ndarray]) -> None:
        for hook in self._evaluation_end:
            hook(self.state, returns)

    def checkpoint_start(self) -> None:
        for hook in self._checkpoint_start:
            hook(self.state)

    def checkpoint_end(self, path: Path) -> None:
        for hook in self._checkpoint_end:
            hook(self.state, path)

    def iteration_end(self, clock: Clock) -> None:
        for hook in self._iteration_end:
            hook(self.state, clock)


class Flushes(Protocol):
    """What the heartbeat calls of the tracker (``tracking.RunTracker``)."""

    def maybe_flush(self) -> None: ...


class TrackerHeartbeat(LoopObserver):
    """Sends what was logged every ``logging.flush_every_s`` (the tracker's own cadence); each flush also
    renews this job's leases on its runs, and raises ``LeaseLost`` if another job took them over."""

    def __init__(self, tracker: Flushes) -> None:
        self.tracker = tracker

    def on_iteration_end(self, state: LoopState, clock: Clock) -> None:
        self.tracker.maybe_flush()
