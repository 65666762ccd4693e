"""Exploration schedules: epsilon as a pure function of absolute env steps.

Interface: ``epsilon(env_step) -> float``, where ``env_step`` counts actions already taken by one
agent. Never a fraction of the run's length, so changing the budget does not change exploration.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from dqnrepro.registry import register


class ExplorationSchedule(Protocol):
    def epsilon(self, env_step: int) -> float: ...


def _check_probability(name: str, value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} ({value}) must be a probability in [0, 1]")
    return float(value)


@register("exploration")
class ExponentialDecay:
    """The seed paper's (and PyTorch's DQN tutorial's) schedule.

    eps(t) = end + (start - end) * exp(-t / decay_steps), t = env steps taken so far.
    """

    def __init__(self, start: float = 0.9, end: float = 0.05, decay_steps: float = 1000) -> None:
        self.start = _check_probability("start", start)
        self.end = _check_probability("end", end)
        if decay_steps <= 0:
            raise ValueError(f"decay_steps ({decay_steps}) must be > 0 env steps")
        self.decay_steps = float(decay_steps)

    def epsilon(self, env_step: int) -> float:
        return self.end + (self.start - self.end) * math.exp(-env_step / self.decay_steps)


@register("exploration")
class LinearDecay:
    """Nature DQN's schedule: ``start`` for ``warmup_steps``, then linear to ``end`` over ``decay_steps``."""

    def __init__(
        self, start: float = 1.0, end: float = 0.05, decay_steps: int = 10_000, warmup_steps: int = 0
    ) -> None:
        self.start = _check_probability("start", start)
        self.end = _check_probability("end", end)
        if decay_steps < 0:
            raise ValueError(f"decay_steps ({decay_steps}) must be >= 0 env steps")
        if warmup_steps < 0:
            raise ValueError(f"warmup_steps ({warmup_steps}) must be >= 0 env steps")
        self.decay_steps = int(decay_steps)
        self.warmup_steps = int(warmup_steps)

    def epsilon(self, env_step: int) -> float:
        t = env_step - self.warmup_steps
        if t <= 0:
            return self.start
        if t >= self.decay_steps:
            return self.end
        return self.start + (self.end - self.start) * t / self.decay_steps


@register("exploration")
class ConstantEpsilon:
    """A fixed epsilon (0 = greedy)."""

    def __init__(self, value: float = 0.1) -> None:
        self.value = _check_probability("value", value)

    def epsilon(self, env_step: int) -> float:
        return self.value


def epsilon_greedy(
    greedy: np.ndarray, epsilon: float | list[float], n_actions: int, rngs: list[np.random.Generator]
) -> np.ndarray:
    """Per agent (``greedy`` ``[K]``, or ``[K, E]`` for its E envs, in env order): with probability
    ``epsilon`` (one for all, or one per agent) a uniform random action, drawn from that agent's
    generator."""
    actions = greedy.copy()
    each = epsilon if isinstance(epsilon, list) else [epsilon] * len(rngs)
    per_agent = actions.reshape(len(rngs), -1)  # a view: [K, E] (E = 1 for ``[K]``)
    for rng, eps, row in zip(rngs, each, per_agent, strict=True):
        for e in range(row.size):
            if rng.random() < eps:
                row[e] = rng.integers(n_actions)
    return actions
