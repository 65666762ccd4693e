"""Replay memories for a population of K agents.

Interface: ``add(obs, action, reward, next_obs, terminated, truncated)`` stores one transition per
agent (numpy arrays with a leading agent axis); ``sample(batch_size)`` returns a ``Batch`` of tensors
``[K, B, ...]`` on the replay's device; ``state_dict()`` / ``load_state_dict()`` for checkpoints.

``terminated`` and ``truncated`` are stored apart: the learner decides whether a time-limit cut ends
bootstrapping (it should not, except in the paper's faithful preset).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
import torch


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


class ReplayMemory(Protocol):
    capacity: int

    def __len__(self) -> int: ...

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None: ...

    def sample(self, batch_size: int) -> Batch: ...

    def keep_agents(self, index: np.ndarray) -> None: ...

    def update_priorities(self, batch: Batch, td_error: torch.Tensor | None) -> None: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class UniformReplay:
    """FIFO ring buffer of the last ``capacity`` transitions per agent, sampled uniformly with replacement.

    Storage is preallocated once as ``[K, capacity, ...]`` tensors. All agents step in lockstep, so
    one write pointer serves them all. Each agent samples its own indices from its own generator.

    ``n_step > 1`` returns n-step transitions (Sutton 1988; as in Rainbow, Hessel et al. 2018): from a
    sampled step t, the rewards r_t + gamma r_t+1 + ... of up to n steps, stopping after the step that
    ends the episode (terminated or truncated) and at the newest stored step, with that last step's
    next observation and flags; the learner discounts the bootstrap by gamma^(steps summed).
    """

    def __init__(
        self,
        capacity: int,
        num_agents: int = 1,
        obs_shape: Sequence[int] = (1,),
        obs_dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        sample_generators: Sequence[np.random.Generator] | None = None,
        n_step: int = 1,
        gamma: float = 0.99,
    ) -> None:
        if int(capacity) < 1:
            raise ValueError(f"capacity ({capacity}) must be a positive number of transitions")
        if int(n_step) < 1:
            raise ValueError(f"n_step ({n_step}) must be >= 1 (1: one-step transitions)")
        self.capacity = int(capacity)
        self.n_step = int(n_step)
        self.gamma = float(gamma)
        self.num_agents = num_agents
        self.device = torch.device(device)
        self.rngs = (
            list(sample_generators)
            if sample_generators is not None
            else [np.random.default_rng() for _ in range(num_agents)]
        )
        shape = (num_agents, self.capacity)
        self.obs = torch.zeros((*shape, *obs_shape), dtype=obs_dtype, device=self.device)
        self.next_obs = torch.zeros_like(self.obs)
        self.action = torch.zeros(shape, dtype=torch.int64, device=self.device)
        self.reward = torch.zeros(shape, dtype=torch.float32, device=self.device)
        self.terminated = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self.truncated = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self._index_agents()
        self.pos = 0  # next slot to write
        self.size = 0

    def _index_agents(self) -> None:
        # Row offsets turn (agent, index) into one flat index: one index_select per field.
        self._row_offset = np.arange(self.num_agents, dtype=np.int64)[:, None] * self.capacity
        # On the CPU, numpy views of the same storage make a write a plain array copy (~1 us per
        # field instead of ~10 us through torch.as_tensor and tensor indexing).
        self._views = [t.numpy() for t in self._fields().values()] if self.device.type == "cpu" else None

    def keep_agents(self, index: np.ndarray) -> None:
        """Keep the agents at positions ``index`` (in that order): their transitions and generators."""
        rows = torch.as_tensor(index, dtype=torch.long, device=self.device)
        for name, buffer in self._fields().items():
            setattr(self, name, buffer.index_select(0, rows))
        self.rngs = [self.rngs[i] for i in index]
        self.num_agents = len(index)
        self._index_agents()

    def __len__(self) -> int:
        return self.size

    def _fields(self) -> dict[str, torch.Tensor]:
        return {
            "obs": self.obs,
            "action": self.action,
            "reward": self.reward,
            "next_obs": self.next_obs,
            "terminated": self.terminated,
            "truncated": self.truncated,
        }

    def add(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        values = (obs, action, reward, next_obs, terminated, truncated)
        if self._views is not None:
            for view, value in zip(self._views, values, strict=True):
                view[:, self.pos] = value
        else:
            for buffer, value in zip(self._fields().values(), values, strict=True):
                buffer[:, self.pos] = torch.as_tensor(value, device=self.device)
        self.pos = (self.pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Per-agent uniform indices ``[K, B]`` into the filled part of the ring."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay memory")
        return np.stack([rng.integers(0, self.size, batch_size) for rng in self.rngs])

    def _rows(self, buffer: torch.Tensor, indices: np.ndarray) -> torch.Tensor:
        flat = torch.from_numpy(
            (indices + self._row_offset.reshape(-1, *[1] * (indices.ndim - 1))).reshape(-1)
        )
        return (
            buffer.flatten(0, 1).index_select(0, flat.to(self.device)).view(*indices.shape, *buffer.shape[2:])
        )

    def gather(self, indices: np.ndarray) -> Batch:
        if self.n_step > 1:
            return self._gather_n_step(indices)
        flat = torch.from_numpy((indices + self._row_offset).reshape(-1)).to(self.device)
        k, b = indices.shape
        out: dict[str, torch.Tensor] = {}
        for name, buffer in self._fields().items():
            rows = buffer.flatten(0, 1).index_select(0, flat)
            out[name] = rows.view(k, b, *buffer.shape[2:])
        return Batch(
            out["obs"], out["action"], out["reward"], out["next_obs"], out["terminated"], out["truncated"]
        )

    def _gather_n_step(self, indices: np.ndarray) -> Batch:
        n = self.n_step
        ahead = (indices[..., None] + np.arange(n)) % self.capacity  # [K, B, n]: t, t+1, ..., t+n-1
        stored = (self.pos - 1 - indices) % self.capacity + 1  # steps from t to the newest, t included
        reward = self._rows(self.reward, ahead)
        ends = self._rows(self.terminated, ahead) | self._rows(self.truncated, ahead)
        offsets = torch.arange(n, device=self.device)
        # step t+j counts if it is stored and no earlier step of the window ended the episode
        ended_before = (ends.long().cumsum(-1) - ends.long()) > 0
        counted = (offsets < torch.from_numpy(stored).to(self.device)[..., None]) & ~ended_before
        n_steps = counted.sum(-1)  # >= 1: step t itself always counts
        discounts = self.gamma ** offsets.to(torch.float32)
        last = np.take_along_axis(ahead, (n_steps - 1).cpu().numpy()[..., None], -1)[..., 0]
        return Batch(
            obs=self._rows(self.obs, indices),
            action=self._rows(self.action, indices),
            reward=(reward * counted * discounts).sum(-1),
            next_obs=self._rows(self.next_obs, last),
            terminated=self._rows(self.terminated, last),
            truncated=self._rows(self.truncated, last),
            n_steps=n_steps,
        )

    def sample(self, batch_size: int) -> Batch:
        return self.gather(self.sample_indices(batch_size))

    def update_priorities(self, batch: Batch, td_error: torch.Tensor | None) -> None:
        """Uniform sampling keeps no priorities."""

    def state_dict(self) -> dict:
        return {
            **{name: t.cpu() for name, t in self._fields().items()},
            "pos": self.pos,
            "size": self.size,
            "rng_states": [rng.bit_generator.state for rng in self.rngs],
        }

    def load_state_dict(self, state: dict) -> None:
        for name, buffer in self._fields().items():
            buffer.copy_(state[name].to(self.device))
        self.pos, self.size = int(state["pos"]), int(state["size"])
        for rng, rng_state in zip(self.rngs, state["rng_states"], strict=True):
            rng.bit_generator.state = rng_state


class SumTree:
    """K sum trees of ``capacity`` leaves each, in one array ``[K, 2 * size]`` (size: a power of two):
    node 1 is a tree's root, node i's children are 2i and 2i + 1, leaf j is node size + j."""

    def __init__(self, num_trees: int, capacity: int) -> None:
        self.depth = max(1, math.ceil(math.log2(capacity)))
        self.size = 1 << self.depth
        self.nodes = np.zeros((num_trees, 2 * self.size))
        self._rows = np.arange(num_trees)[:, None]

    def total(self) -> np.ndarray:
        return self.nodes[:, 1]

    def leaves(self, leaves: np.ndarray) -> np.ndarray:
        return self.nodes[self._rows, leaves + self.size]

    def update(self, leaves: np.ndarray, values: np.ndarray) -> None:
        """Set leaves ``[K, M]`` to ``values``, then recompute their ancestors (repeated leaves are fine)."""
        node = leaves + self.size
        self.nodes[self._rows, node] = values
        for _ in range(self.depth):
            node = node // 2
            self.nodes[self._rows, node] = (
                self.nodes[self._rows, 2 * node] + self.nodes[self._rows, 2 * node + 1]
            )

    def find(self, prefix: np.ndarray) -> np.ndarray:
        """Per tree, the leaf where the running sum of leaves passes ``prefix`` ``[K, B]``."""
        node = np.ones(prefix.shape, dtype=np.int64)
        prefix = prefix.copy()
        for _ in range(self.depth):
            left = self.nodes[self._rows, 2 * node]
            right = prefix >= left
            prefix -= left * right
            node = 2 * node + right
        return node - self.size


class PrioritizedReplay(UniformReplay):
    """Proportional prioritized replay (Schaul, Quan, Antonoglou & Silver 2016, "Prioritized Experience
    Replay"): transition i is sampled with probability p_i^alpha / sum_j p_j^alpha, p_i = |TD error| + eps
    (new transitions get the largest priority seen so far), and its loss is weighted by the importance-
    sampling weight (N P(i))^-beta / max_j w_j over the minibatch, beta annealed linearly from
    ``beta_start`` to 1 over ``beta_steps`` env steps. One sum tree per agent; stratified sampling
    (one draw per 1/B of the total), each agent from its own generator.
    """

    def __init__(
        self,
        capacity: int,
        num_agents: int = 1,
        obs_shape: Sequence[int] = (1,),
        obs_dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        sample_generators: Sequence[np.random.Generator] | None = None,
        n_step: int = 1,
        gamma: float = 0.99,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(capacity, num_agents, obs_shape, obs_dtype, device, sample_generators, n_step, gamma)
        if alpha < 0:
            raise ValueError(f"alpha ({alpha}) must be >= 0 (0: uniform sampling)")
        if not 0.0 <= beta_start <= 1.0:
            raise ValueError(f"beta_start ({beta_start}) must be in [0, 1]")
        if int(beta_steps) < 1:
            raise ValueError(f"beta_steps ({beta_steps}) must be >= 1 env steps")
        if eps <= 0:
            raise ValueError(f"eps ({eps}) must be > 0")
        self.alpha, self.beta_start, self.beta_steps, self.eps = alpha, beta_start, int(beta_steps), eps
        self.tree = SumTree(num_agents, self.capacity)
        self.max_priority = np.ones(num_agents)
        self.env_steps = 0  # add() calls: one per env step

    @property
    def beta(self) -> float:
        return self.beta_start + (1.0 - self.beta_start) * min(1.0, self.env_steps / self.beta_steps)

    def add(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        slot = np.full((self.num_agents, 1), self.pos)
        super().add(obs, action, reward, next_obs, terminated, truncated)
        self.tree.update(slot, self.max_priority[:, None] ** self.alpha)
        self.env_steps += 1

    def sample_indices(self, batch_size: int) -> np.ndarray:
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay memory")
        u = np.stack([rng.random(batch_size) for rng in self.rngs])
        prefix = (np.arange(batch_size) + u) / batch_size * self.tree.total()[:, None]
        return np.minimum(self.tree.find(prefix), self.size - 1)  # float round-off at the very end

    def importance_weights(self, indices: np.ndarray) -> np.ndarray:
        """(N P(i))^-beta for the sampled slots ``[K, B]``, divided by each agent's largest in the batch."""
        probs = self.tree.leaves(indices) / self.tree.total()[:, None]
        weights = (self.size * probs) ** -self.beta
        return weights / weights.max(axis=1, keepdims=True)

    def sample(self, batch_size: int) -> Batch:
        indices = self.sample_indices(batch_size)
        weights = self.importance_weights(indices)
        return self.gather(indices)._replace(
            weights=torch.as_tensor(weights, dtype=torch.float32, device=self.device), indices=indices
        )

    def update_priorities(self, batch: Batch, td_error: torch.Tensor | None) -> None:
        if batch.indices is None or td_error is None:
            return
        priority = td_error.detach().abs().cpu().double().numpy() + self.eps
        self.tree.update(batch.indices, priority**self.alpha)
        self.max_priority = np.maximum(self.max_priority, priority.max(axis=1))

    def keep_agents(self, index: np.ndarray) -> None:
        super().keep_agents(index)
        self.tree.nodes, self.tree._rows = self.tree.nodes[index], np.arange(len(index))[:, None]
        self.max_priority = self.max_priority[index]

    def state_dict(self) -> dict:
        return {
            **super().state_dict(),
            "priorities": torch.from_numpy(self.tree.nodes.copy()),
            "max_priority": torch.from_numpy(self.max_priority.copy()),
            "env_steps": self.env_steps,
        }

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.tree.nodes = state["priorities"].numpy().copy()
        self.max_priority = state["max_priority"].numpy().copy()
        self.env_steps = int(state["env_steps"])
