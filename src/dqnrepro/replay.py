"""Replay memories for a population of K agents.

Interface: ``add(obs, action, reward, next_obs, terminated, truncated)`` stores one transition per
agent (numpy arrays with a leading agent axis); ``sample(batch_size)`` returns a ``Batch`` of tensors
``[K, B, ...]`` on the replay's device; ``state_dict()`` / ``load_state_dict()`` for checkpoints.

``terminated`` and ``truncated`` are stored apart: the learner decides whether a time-limit cut ends
bootstrapping (it should not, except in the paper's faithful preset).
"""

from __future__ import annotations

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
        out = {}
        for name, buffer in self._fields().items():
            rows = buffer.flatten(0, 1).index_select(0, flat)
            out[name] = rows.view(k, b, *buffer.shape[2:])
        return Batch(**out)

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
