"""Action selection while training (the ``exploration`` group): each env's action from the agent's
action values and the rule's own schedule, in the agent's own random stream.

Interface (``ActionRule``):
- ``schedule(env_step) -> float``: the rule's parameter (epsilon, a temperature) as a pure function of
  the env steps one agent has taken; never a fraction of the run's length, so a change of budget does
  not change exploration.
- ``select(q [K, E, A], values [K], rngs [K]) -> actions [K, E]``: agent k's E actions from its action
  values (DQN's Q, C51/QR/IQN's means, a noisy net's under fresh noise: ``behaviour_q``), its schedule's
  value and its generator.
- ``logged_as`` / ``shown_as``: the schedule's metric (``train/<logged_as>``) and its progress-bar label.
Evaluation is greedy (or eval-epsilon) whatever the rule: ``evaluation.py``.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from dqnrepro.registry import declare_interface, register


@runtime_checkable
class ActionRule(Protocol):
    logged_as: str
    shown_as: str

    def schedule(self, env_step: int) -> float: ...

    def select(self, q: torch.Tensor, values: list[float], rngs: list[np.random.Generator]) -> np.ndarray: ...


declare_interface("exploration", ActionRule)


class EpsilonGreedy:
    """The epsilon rules' selection: the greedy action of the values, and with probability epsilon a
    uniform random one (``epsilon_greedy``). A subclass says ``epsilon(env_step)``."""

    logged_as, shown_as = "epsilon", "eps"

    def epsilon(self, env_step: int) -> float:
        raise NotImplementedError

    def schedule(self, env_step: int) -> float:
        return self.epsilon(env_step)

    def select(self, q: torch.Tensor, values: list[float], rngs: list[np.random.Generator]) -> np.ndarray:
        return epsilon_greedy(q.argmax(dim=-1).cpu().numpy(), values, q.shape[-1], rngs)


def linear(t: int, start: float, end: float, decay_steps: int, warmup_steps: int) -> float:
    """``start`` for ``warmup_steps``, then linear to ``end`` over ``decay_steps``, then ``end``."""
    t = t - warmup_steps
    if t <= 0:
        return start
    if t >= decay_steps:
        return end
    return start + (end - start) * t / decay_steps


def _check_probability(name: str, value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} ({value}) must be a probability in [0, 1]")
    return float(value)


@register("exploration")
class ExponentialDecay(EpsilonGreedy):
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
class LinearDecay(EpsilonGreedy):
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
        return linear(env_step, self.start, self.end, self.decay_steps, self.warmup_steps)


@register("exploration")
class ConstantEpsilon(EpsilonGreedy):
    """A fixed epsilon (0 = greedy)."""

    def __init__(self, value: float = 0.1) -> None:
        self.value = _check_probability("value", value)

    def epsilon(self, env_step: int) -> float:
        return self.value


@register("exploration")
class Boltzmann:
    """Boltzmann (softmax) exploration: action a with probability softmax(Q(s, .) / T)_a, the temperature
    T ``start`` for ``warmup_steps``, then linear to ``end`` over ``decay_steps`` (Sutton & Barto 2018,
    sec. 13.1). A small T is nearly greedy, a large one nearly uniform; T is in the units of Q, so its
    scale is the env's returns'. One uniform draw per env from the agent's generator picks the action
    by the inverse of the distribution's cumulative sum (in float64)."""

    logged_as, shown_as = "temperature", "temp"

    def __init__(
        self, start: float = 1.0, end: float = 0.05, decay_steps: int = 10_000, warmup_steps: int = 0
    ) -> None:
        for name, value in (("start", start), ("end", end)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} ({value}) must be a temperature > 0")
        if decay_steps < 0:
            raise ValueError(f"decay_steps ({decay_steps}) must be >= 0 env steps")
        if warmup_steps < 0:
            raise ValueError(f"warmup_steps ({warmup_steps}) must be >= 0 env steps")
        self.start, self.end = float(start), float(end)
        self.decay_steps, self.warmup_steps = int(decay_steps), int(warmup_steps)

    def schedule(self, env_step: int) -> float:
        return linear(env_step, self.start, self.end, self.decay_steps, self.warmup_steps)

    def select(self, q: torch.Tensor, values: list[float], rngs: list[np.random.Generator]) -> np.ndarray:
        probs = softmax_policy(q.double().cpu().numpy(), np.asarray(values, dtype=np.float64))
        cumulative = probs.cumsum(axis=-1)
        draws = np.stack([rng.random(probs.shape[1]) for rng in rngs])  # [K, E]
        actions = (cumulative < draws[..., None] * cumulative[..., -1:]).sum(axis=-1)
        return np.minimum(actions, probs.shape[-1] - 1)


def softmax_policy(q: np.ndarray, temperature: np.ndarray) -> np.ndarray:
    """``q`` ``[K, E, A]``, one temperature per agent ``[K]`` -> softmax(q / T) over the actions."""
    logits = q / temperature[:, None, None]
    weights = np.exp(logits - logits.max(axis=-1, keepdims=True))
    return weights / weights.sum(axis=-1, keepdims=True)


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
