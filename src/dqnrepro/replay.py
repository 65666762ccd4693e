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
    """

    def __init__(
        self,
        capacity: int,
        num_agents: int = 1,
        obs_shape: Sequence[int] = (1,),
        obs_dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        sample_generators: Sequence[np.random.Generator] | None = None,
    ) -> None:
        if int(capacity) < 1:
            raise ValueError(f"capacity ({capacity}) must be a positive number of transitions")
        self.capacity = int(capacity)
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

    def gather(self, indices: np.ndarray) -> Batch:
        flat = torch.from_numpy((indices + self._row_offset).reshape(-1)).to(self.device)
        k, b = indices.shape
        out = {}
        for name, buffer in self._fields().items():
            rows = buffer.flatten(0, 1).index_select(0, flat)
            out[name] = rows.view(k, b, *buffer.shape[2:])
        return Batch(**out)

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
