"""Test-only fault injection, driven by the ``debug.*`` keys (``train.yaml``'s ``debug`` section).

Interface:
- ``FaultInjection(debug)``: at env step ``debug.nan_weights_at_env_step`` (the iteration that takes the
  loop to or past it), agent ``debug.nan_agent``'s online weights become NaN: what a diverging agent
  looks like, so that the tests of failing agents need no real divergence.

It is a loop observer (``observers.LoopObserver``) at ``on_learning_end``, where the fault always came:
after the iteration's learning phase and target update, before its reporting. It is the one observer
that changes what it observes, which is its purpose; the loop imports this module only when a
``debug.*`` key is set.
"""

from __future__ import annotations

import torch

from dqnrepro.clocks import Clock
from dqnrepro.config.schema import DebugSettings
from dqnrepro.observers import LoopObserver
from dqnrepro.state import LoopState


class FaultInjection(LoopObserver):
    def __init__(self, debug: DebugSettings) -> None:
        self.at_env_step = debug.nan_weights_at_env_step
        self.agent = debug.nan_agent

    def on_learning_end(self, state: LoopState, clock: Clock) -> None:
        at = self.at_env_step  # the iteration that takes the loop to or past it
        reached = at is not None and clock.loop_step - clock.advanced < at <= clock.loop_step
        if reached and state.population.active[self.agent]:
            with torch.no_grad():
                state.components.learner.flat_online[state.population.row(self.agent)] = float("nan")
