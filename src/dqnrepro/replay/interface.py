"""The replay family's interface: what every store shares, and what a replay memory adds.

Interface: ``Batch`` (a minibatch of tensors ``[K, B, ...]``: the transitions, and n-step counts,
importance weights, sampled slots or a rollout's targets where a store has them); ``TransitionStore``
(the family's interface, declared to the registry: ``add``, ``row_sizes``, ``keep_agents``,
``reset_row``, ``state_dict`` / ``load_state_dict`` and the class's ``collector``, a rollout store's
too); ``ReplayMemory`` (a store that also ``sample``s and ``update_priorities``).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch

from dqnrepro.registry import declare_interface


class Batch(NamedTuple):
    obs: torch.Tensor  # [K, B, *obs_shape]
    action: torch.Tensor  # [K, B] int64
    reward: torch.Tensor  # [K, B] float32, already clipped
    next_obs: torch.Tensor  # [K, B, *obs_shape], the true final observation at episode ends
    terminated: torch.Tensor  # [K, B] bool: the MDP ended (no bootstrap)
    truncated: torch.Tensor  # [K, B] bool: cut by a time limit (bootstrap unless told otherwise)
    # n-step replay: transitions summed into each sample [K, B] (reward is then their discounted sum,
    # next_obs / terminated / truncated those of the last one); None means one step each
    n_steps: torch.Tensor | None = None
    # prioritized replay: importance-sampling weights [K, B] for the loss, and the sampled slots
    weights: torch.Tensor | None = None
    indices: np.ndarray | None = None
    # a rollout store's minibatches (rollout.py): each transition's regression target [K, B], computed
    # over the whole rollout before the learning phase (PQN's Q(lambda) returns); None for a replay
    target: torch.Tensor | None = None


@runtime_checkable
class TransitionStore(Protocol):
    """The replay family's interface: what the loop, the population and checkpoints call of a store, and
    the collector that learns from it (``collectors.py``: ``ReplayCollector`` for a replay memory, which
    also samples, below; ``RolloutCollector`` for ``rollout.RolloutStore``)."""

    capacity: int
    collector: type

    def __len__(self) -> int: ...

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        episode_end: np.ndarray | None = None,
    ) -> None: ...

    def row_sizes(self) -> np.ndarray: ...

    def keep_agents(self, index: np.ndarray) -> None: ...

    def reset_row(self, row: int, sample_generator: np.random.Generator) -> None: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


@runtime_checkable
class ReplayMemory(TransitionStore, Protocol):
    """A replay memory: a store that samples minibatches of old transitions (``ReplayCollector``'s)."""

    def sample(self, batch_size: int, rows: np.ndarray | None = None) -> Batch: ...

    def update_priorities(
        self, batch: Batch, priority: torch.Tensor | None, rows: np.ndarray | None = None
    ) -> None: ...


declare_interface("replay", TransitionStore)
