"""The rollout store (``replay=rollout``): the ``replay`` group's option for learners that learn over
their last rollout instead of sampling a replay of old transitions (PQN, Gallici et al. 2024).

Interface (the replay family's, ``replay.TransitionStore``): ``add(...)`` writes one step of every env of
every agent (numpy arrays ``[K * E, ...]``, agent k's E envs at ``k * E ...``) at the rollout's next
position; ``row_sizes()`` says how much of the rollout is written; ``state_dict()`` /
``load_state_dict()`` keep a rollout half written (a checkpoint may fall anywhere inside one). What its
collector (``collectors.RolloutCollector``, the class's ``collector``) reads in a learning phase:
``rollout()`` (the full rollout), ``permutation()`` (each agent's own order of its transitions, from
its ``replay`` stream), ``minibatch(index, targets)`` (those transitions with their targets) and
``clear()`` (the next rollout begins). A learner that keeps its acting values (PQN's fast path) hands
them to ``note_acting_values(values)`` each step; ``acting_values()`` gives them back for the targets.

A rollout is ``num_steps`` steps of each of an agent's E envs (``[K, T, E, ...]`` tensors). When it is
full, its collector asks the learner for the rollout's regression targets (PQN's Q(lambda) returns), then
runs ``update_epochs`` passes over it, each a fresh permutation of its T x E transitions cut into
``num_minibatches`` minibatches; every minibatch carries its transitions' targets (``Batch.target``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from dqnrepro.collectors import RolloutCollector
from dqnrepro.registry import register
from dqnrepro.replay import Batch


class Rollout(NamedTuple):
    """One rollout of every agent: ``[K, T, E, ...]`` (T steps of each of the E envs)."""

    obs: torch.Tensor
    action: torch.Tensor  # int64
    reward: torch.Tensor  # float32, as the reward_clip group transformed it
    next_obs: torch.Tensor  # the true last observation where an episode ended
    terminated: torch.Tensor  # bool: no bootstrap (for learning: Atari's lost life too)
    truncated: torch.Tensor  # bool: cut by a time limit
    episode_end: torch.Tensor  # bool: the env's episode ended here (the next step is another episode's)


class ActedValues(NamedTuple):
    """The state values a rollout's steps were acted on with, as each step's next-state value:
    ``values[k, t, e]`` = V(s_{t+1}) of agent k's env e where ``known[t]`` (that step's successor was
    acted on in this rollout; where the episode ended there, the value is of the next episode's first
    state, not of this one's last: a learner recomputes those)."""

    values: torch.Tensor  # [K, T, E] float32
    known: torch.Tensor  # [T] bool


@register("replay")
class RolloutStore:
    """The last ``num_steps`` steps of each env of each agent, learned over in ``update_epochs`` passes
    of ``num_minibatches`` minibatches."""

    collector = RolloutCollector  # what learns from it: a phase per full rollout

    def __init__(
        self,
        num_steps: int,
        update_epochs: int,
        num_minibatches: int,
        *,
        num_agents: int,
        obs_shape: Sequence[int],
        obs_dtype: torch.dtype,
        device: torch.device,
        sample_generators: Sequence[np.random.Generator],
        envs_per_agent: int = 1,
        gamma: float = 0.99,  # the learner's; the store does not discount
        frame_stack: int = 0,
    ) -> None:
        for key, value in (
            ("num_steps", num_steps),
            ("update_epochs", update_epochs),
            ("num_minibatches", num_minibatches),
        ):
            if int(value) < 1:
                raise ValueError(f"{key} ({value}) must be >= 1")
        if frame_stack:
            raise ValueError(
                f"frame_stack: the rollout store keeps whole observations; env.frame_stack ({frame_stack}) "
                "needs a replay memory"
            )
        self.num_steps, self.envs = int(num_steps), int(envs_per_agent)
        self.update_epochs, self.num_minibatches = int(update_epochs), int(num_minibatches)
        if (self.num_steps * self.envs) % self.num_minibatches:
            raise ValueError(
                f"num_minibatches ({num_minibatches}) must divide a rollout's num_steps x env.num_envs "
                f"({self.num_steps} x {self.envs}) transitions"
            )
        if len(sample_generators) != num_agents:
            raise ValueError(f"one sample generator per agent ({num_agents}), got {len(sample_generators)}")
        self.capacity = self.num_steps * self.envs  # transitions per agent
        self.num_agents, self.device = num_agents, device
        self.rngs = list(sample_generators)
        K, T, E = num_agents, self.num_steps, self.envs
        self.buffers = Rollout(
            torch.zeros((K, T, E, *obs_shape), dtype=obs_dtype, device=device),
            torch.zeros((K, T, E), dtype=torch.int64, device=device),
            torch.zeros((K, T, E), dtype=torch.float32, device=device),
            torch.zeros((K, T, E, *obs_shape), dtype=obs_dtype, device=device),
            torch.zeros((K, T, E), dtype=torch.bool, device=device),
            torch.zeros((K, T, E), dtype=torch.bool, device=device),
            torch.zeros((K, T, E), dtype=torch.bool, device=device),
        )
        self.acted = ActedValues(
            torch.zeros((K, T, E), dtype=torch.float32, device=device),
            torch.zeros(T, dtype=torch.bool, device=device),
        )
        self.pos = 0  # steps of the rollout written

    def __len__(self) -> int:
        return self.pos * self.envs

    def row_sizes(self) -> np.ndarray:
        """Transitions of the rollout under way, per row (the rows fill in lockstep)."""
        return np.full(self.num_agents, self.pos * self.envs)

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        episode_end: np.ndarray | None = None,
    ) -> None:
        """Step ``pos`` of every env of every agent (``[K * E, ...]`` arrays)."""
        if self.pos == self.num_steps:
            raise RuntimeError("the rollout is full: its learning phase comes before the next step")
        if episode_end is None:
            episode_end = terminated | truncated
        shape = (self.num_agents, self.envs)
        for buffer, value in zip(
            self.buffers, (obs, action, reward, next_obs, terminated, truncated, episode_end), strict=True
        ):
            buffer[:, self.pos] = torch.as_tensor(np.asarray(value)).view(*shape, *buffer.shape[3:])
        self.acted.known[self.pos] = False  # its successor is not acted on yet
        self.pos += 1

    def note_acting_values(self, values: torch.Tensor) -> None:
        """The state values ``[K, E]`` this step acted on: the next-state values of the step before it
        (written after this step's ``add``)."""
        if self.pos >= 2:
            self.acted.values[:, self.pos - 2] = values
            self.acted.known[self.pos - 2] = True

    def acting_values(self) -> ActedValues:
        return self.acted

    def rollout(self) -> Rollout:
        """The rollout, ``[K, T, E, ...]``; its learning phase needs every step written."""
        if self.pos != self.num_steps:
            raise RuntimeError(
                f"a learning phase needs a full rollout ({self.pos} of {self.num_steps} steps)"
            )
        return self.buffers

    def permutation(self) -> torch.Tensor:
        """An epoch's order of each agent's T x E transitions ``[K, T * E]``, drawn from its own stream."""
        self.rollout()  # (full)
        return torch.from_numpy(np.stack([g.permutation(self.capacity) for g in self.rngs])).to(self.device)

    def minibatch(self, index: torch.Tensor, targets: torch.Tensor) -> Batch:
        """The transitions at ``index`` ``[K, B]`` (positions in each agent's flattened rollout), with
        their ``targets`` (``[K, T * E]``: the rollout's)."""
        flat = [b.reshape(self.num_agents, self.capacity, *b.shape[3:]) for b in self.buffers]

        def pick(buffer: torch.Tensor) -> torch.Tensor:
            at = index.view(*index.shape, *[1] * (buffer.dim() - 2)).expand(*index.shape, *buffer.shape[2:])
            return buffer.gather(1, at)

        obs, action, reward, next_obs, terminated, truncated, _ = (pick(b) for b in flat)
        return Batch(obs, action, reward, next_obs, terminated, truncated, target=pick(targets))

    def clear(self) -> None:
        """The learning phase is over: the next rollout begins (its slots are written before read)."""
        self.pos = 0

    def keep_agents(self, index: np.ndarray) -> None:
        """Keep the agents at positions ``index`` (in that order): their rollouts and generators."""
        rows = torch.as_tensor(index, dtype=torch.long, device=self.device)
        self.buffers = Rollout(*(b.index_select(0, rows) for b in self.buffers))
        self.acted = ActedValues(self.acted.values.index_select(0, rows), self.acted.known)
        self.rngs = [self.rngs[i] for i in index]
        self.num_agents = len(index)

    def reset_row(self, row: int, sample_generator: np.random.Generator) -> None:
        raise NotImplementedError("a rollout store does not hand rows on (refused at build time)")

    def state_dict(self) -> dict:
        """The rollout so far (all T slots; those at and after ``pos`` are not read) and the streams."""
        return {
            **{name: t.cpu() for name, t in self.buffers._asdict().items()},
            "acted_values": self.acted.values.cpu(),
            "acted_known": self.acted.known.cpu(),
            "pos": self.pos,
            "rng_states": [rng.bit_generator.state for rng in self.rngs],
        }

    def load_state_dict(self, state: dict) -> None:
        for name, buffer in self.buffers._asdict().items():
            buffer.copy_(state[name].to(self.device))
        self.pos = int(state["pos"])
        if "acted_values" in state:
            self.acted.values.copy_(state["acted_values"].to(self.device))
            self.acted.known.copy_(state["acted_known"].to(self.device))
        else:  # a checkpoint from before acting values were kept: its steps' values are recomputed
            self.acted.known.zero_()
        if len(state["rng_states"]) != len(self.rngs):
            raise ValueError(f"rng_states holds {len(state['rng_states'])} streams, not {len(self.rngs)}")
        for rng, rng_state in zip(self.rngs, state["rng_states"], strict=True):
            rng.bit_generator.state = rng_state
