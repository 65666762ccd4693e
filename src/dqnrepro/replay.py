"""Replay memories for a population of K agents.

Interface: ``add(obs, action, reward, next_obs, terminated, truncated)`` stores one transition per
env of every agent (numpy arrays ``[K * E, ...]``, agent k's E envs at ``k * E ...``);
``sample(batch_size, rows)`` returns a ``Batch`` of tensors ``[K, B, ...]`` on the replay's device
(``rows``: only those rows draw; the others get placeholder transitions and their generators do not
move); ``state_dict()`` / ``load_state_dict()`` for checkpoints. A replay memory is learned from by
``collectors.ReplayCollector`` (the class's ``collector``), on ``agent.*``'s schedule; the family's
interface (``TransitionStore``) is what every store shares, a rollout store too.

A refilling population hands a row to a new agent mid-job (``reset_row``): the row keeps the shared
write pointer but remembers where its agent's ring starts (``offsets``) and how many transitions it
has written (``row_sizes``), so its slots are the agent's own ring rotated, and it samples exactly the
transitions it would have sampled alone.

``terminated`` and ``truncated`` are stored apart: the learner decides whether a time-limit cut ends
bootstrapping (it should not, except in the paper's faithful preset). ``episode_end`` (default:
terminated or truncated) is where the environment's own episode ended; it differs from ``terminated``
when a lost life counts as terminal for learning while the game goes on (Atari).

With E envs per agent (``env.num_envs``) each env keeps its own stretch of its agent's ring,
interleaved: an ``add`` writes the E slots ``pos ... pos + E - 1``, so env e's consecutive steps lie E
slots apart. An n-step window, a frame stack and an episode's end follow that stride and never mix two
envs' steps; the sampler draws over all the agent's slots, whichever env wrote them. Capacities are in
transitions (a multiple of E); ``pos``, ``size`` and ``written`` count slots.

Observations are kept by an observation store: whole (``obs`` and ``next_obs`` per slot), or, for
stacked frames (Atari), one frame per slot from which the stacks are rebuilt (``StackedFrames``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch

from dqnrepro.collectors import ReplayCollector
from dqnrepro.registry import declare_interface, register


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


def _flat_index(indices: np.ndarray, capacity: int, device: torch.device) -> torch.Tensor:
    """Indices ``[K, ...]`` into each agent's ring as one index into the flattened ``[K * capacity]`` axis."""
    rows = np.arange(indices.shape[0], dtype=np.int64).reshape(-1, *[1] * (indices.ndim - 1)) * capacity
    return torch.from_numpy((indices + rows).reshape(-1)).to(device)


def _gather(buffer: torch.Tensor, indices: np.ndarray, flat: torch.Tensor | None = None) -> torch.Tensor:
    """``buffer[k, indices[k, ...]]`` for a buffer ``[K, capacity, ...]``; ``flat`` if already computed."""
    if flat is None:
        flat = _flat_index(indices, buffer.shape[1], buffer.device)
    return buffer.flatten(0, 1).index_select(0, flat).view(*indices.shape, *buffer.shape[2:])


class WholeObservations:
    """Each slot keeps its observation and next observation as they are."""

    history = 0  # slots at the old end of a full ring that cannot be sampled

    def __init__(self, num_agents: int, capacity: int, obs_shape, dtype, device) -> None:
        self.obs = torch.zeros((num_agents, capacity, *obs_shape), dtype=dtype, device=device)
        self.next_obs = torch.zeros_like(self.obs)

    def fields(self) -> dict[str, torch.Tensor]:
        return {"obs": self.obs, "next_obs": self.next_obs}

    def write(self, slots: slice, obs, next_obs, episode_end, views=None) -> None:
        """Observations ``[K, E, ...]`` into each agent's ``slots`` (its E envs' new ones)."""
        if views is not None:
            views["obs"][:, slots], views["next_obs"][:, slots] = obs, next_obs
        else:
            self.obs[:, slots] = torch.as_tensor(obs, device=self.obs.device)
            self.next_obs[:, slots] = torch.as_tensor(next_obs, device=self.obs.device)

    def observations(self, indices: np.ndarray, flat: torch.Tensor | None = None) -> torch.Tensor:
        return _gather(self.obs, indices, flat)

    def next_observations(
        self, indices: np.ndarray, newest: int, flat: torch.Tensor | None = None
    ) -> torch.Tensor:
        return _gather(self.next_obs, indices, flat)

    def keep_agents(self, index: np.ndarray) -> None:
        pass

    def reset_row(self, row: int) -> None:
        pass

    def extra_state(self) -> dict:
        return {}

    def load_extra_state(self, state: dict) -> None:
        pass


class StackedFrames:
    """Stacked-frame observations ``[S, *frame]`` (Atari's 4 x 84 x 84) kept as one frame per slot: the
    newest frame of the slot's observation. A stack is rebuilt from the slot and the S - 1 before it,
    with zero frames before the episode's first observation (Gymnasium's ``FrameStackObservation`` with
    ``padding_type="zero"``, which the env must use; DeepMind's replay pads the same way). The next
    observation is the next slot's stack, except where an episode ended (its final frame is kept aside,
    one per episode end) and at the newest slot (its next frame is kept until the next write). So 1M
    uint8 Atari transitions take ~7 GB instead of 56 GB for obs and next_obs stacks. The S - 1 oldest
    slots of a full ring lost a frame of their history and are not sampled. With E envs per agent, a
    slot's frame history lies E, 2E, ... slots back (its env's stretch).
    """

    def __init__(self, num_agents: int, capacity: int, obs_shape, dtype, device, envs_per_agent=1) -> None:
        self.stack = int(obs_shape[0])
        self.history = self.stack - 1
        self.stride = int(envs_per_agent)  # E: an env's consecutive steps lie E slots apart
        self.device = torch.device(device)
        self.frames = torch.zeros((num_agents, capacity, *obs_shape[1:]), dtype=dtype, device=device)
        self.first = torch.zeros((num_agents, capacity), dtype=torch.bool, device=device)  # starts an episode
        self.ended = torch.zeros((num_agents, capacity), dtype=torch.bool, device=device)  # ends one
        E = self.stride  # per env: its newest next frame, and whether its next slot starts an episode
        self.latest_next = torch.zeros((num_agents, E, *obs_shape[1:]), dtype=dtype, device=device)
        self.next_is_first = np.ones((num_agents, E), dtype=bool)
        self.final_frames: list[dict[int, torch.Tensor]] = [{} for _ in range(num_agents)]

    def fields(self) -> dict[str, torch.Tensor]:
        return {"frames": self.frames, "first": self.first, "ended": self.ended}

    def write(self, slots: slice, obs, next_obs, episode_end, views=None) -> None:
        """Stacks ``[K, E, S, ...]`` into each agent's ``slots`` (its E envs' new ones)."""
        obs, next_obs = np.asarray(obs), np.asarray(next_obs)
        episode_end = np.asarray(episode_end, dtype=bool)
        newest_next = torch.as_tensor(next_obs[:, :, -1], device=self.device)  # [K, E, *frame]
        self.frames[:, slots] = torch.as_tensor(obs[:, :, -1], device=self.device)
        self.first[:, slots] = torch.as_tensor(self.next_is_first, device=self.device)
        self.ended[:, slots] = torch.as_tensor(episode_end, device=self.device)
        for k, finals in enumerate(self.final_frames):
            for e, slot in enumerate(range(slots.start, slots.stop)):
                finals.pop(slot, None)
                if episode_end[k, e]:
                    finals[slot] = newest_next[k, e].clone()
        self.latest_next.copy_(newest_next)
        self.next_is_first = episode_end.copy()

    def observations(self, indices: np.ndarray, flat: torch.Tensor | None = None) -> torch.Tensor:
        capacity, E = self.frames.shape[1], self.stride
        back = np.arange(self.stack - 1, -1, -1) * E  # frame j of a stack is `back[j]` slots before
        frames = _gather(self.frames, (indices[..., None] - back) % capacity)  # [K, B, S, *frame]
        # the frame d steps back belongs to the episode if none of the d newer steps starts one
        starts = _gather(self.first, (indices[..., None] - np.arange(self.history) * E) % capacity)
        blocked = torch.cat([torch.zeros_like(starts[..., :1]), starts.cumsum(-1) > 0], -1)  # by d
        keep = ~blocked.flip(-1)  # in stack order (oldest first)
        return frames * keep.view(*keep.shape, *[1] * (frames.dim() - keep.dim())).to(frames.dtype)

    def next_observations(
        self, indices: np.ndarray, newest: int, flat: torch.Tensor | None = None
    ) -> torch.Tensor:
        capacity, E = self.frames.shape[1], self.stride
        stacks = self.observations(indices)
        following = _gather(self.frames, (indices + E) % capacity)  # its env's next slot's frame
        is_newest = torch.from_numpy((newest - indices) % capacity < E).to(self.device)  # the last write
        if is_newest.any():
            latest = _gather(self.latest_next, indices % E)  # [K, B, *frame]: each slot's env's
            following = torch.where(
                is_newest.view(*is_newest.shape, *[1] * (following.dim() - 2)), latest, following
            )
        ended = _gather(self.ended, indices).cpu().numpy()
        for k, b in zip(*np.nonzero(ended), strict=True):
            following[k, b] = self.final_frames[k][int(indices[k, b])]
        return torch.cat([stacks[:, :, 1:], following.unsqueeze(2)], 2)

    def reset_row(self, row: int) -> None:
        """A new agent's row: no episode under way, no final frames, no stale episode flags."""
        self.first[row] = False
        self.ended[row] = False
        self.latest_next[row] = 0
        self.next_is_first[row] = True
        self.final_frames[row] = {}

    def keep_agents(self, index: np.ndarray) -> None:
        rows = torch.as_tensor(index, dtype=torch.long, device=self.device)
        self.latest_next = self.latest_next.index_select(0, rows)
        self.next_is_first = self.next_is_first[index]
        self.final_frames = [self.final_frames[i] for i in index]

    def extra_state(self) -> dict:
        # final frames as [K, M, *frame] padded tensors, slots -1 where unused: tensors with an agent axis
        most = max(1, *(len(f) for f in self.final_frames))
        slots = torch.full((len(self.final_frames), most), -1, dtype=torch.long)
        frames = torch.zeros((len(self.final_frames), most, *self.frames.shape[2:]), dtype=self.frames.dtype)
        for k, finals in enumerate(self.final_frames):
            for j, (slot, frame) in enumerate(sorted(finals.items())):
                slots[k, j], frames[k, j] = slot, frame.cpu()
        one_env = self.stride == 1  # kept as [K, ...], as before envs per agent
        return {
            "latest_next": (self.latest_next[:, 0] if one_env else self.latest_next).cpu(),
            "next_is_first": torch.from_numpy(
                (self.next_is_first[:, 0] if one_env else self.next_is_first).copy()
            ),
            "final_slots": slots,
            "final_frames": frames,
        }

    def load_extra_state(self, state: dict) -> None:
        self.latest_next.copy_(state["latest_next"].to(self.device).reshape(self.latest_next.shape))
        self.next_is_first = state["next_is_first"].numpy().reshape(self.next_is_first.shape).copy()
        self.final_frames = [
            {int(slot): frame.to(self.device) for slot, frame in zip(slots, frames, strict=True) if slot >= 0}
            for slots, frames in zip(state["final_slots"], state["final_frames"], strict=True)
        ]


@register("replay")
class UniformReplay:
    """FIFO ring buffer of the last ``capacity`` transitions per agent, sampled uniformly with replacement.

    Storage is preallocated once as ``[K, capacity, ...]`` tensors. All agents step in lockstep, so
    one write pointer serves them all; with ``envs_per_agent`` E each add writes E slots (one per env,
    each env's steps E slots apart). Each agent samples its own indices from its own generator.
    ``frame_stack`` (from the env: its observations stack that many frames) keeps one frame per slot.

    ``n_step > 1`` returns n-step transitions (Sutton 1988; as in Rainbow, Hessel et al. 2018): from a
    sampled step t, the rewards r_t + gamma r_t+1 + ... of up to n steps, stopping after the step that
    ends the episode (terminated or truncated) and at the newest stored step, with that last step's
    next observation and flags; the learner discounts the bootstrap by gamma^(steps summed).
    """

    collector = ReplayCollector  # what learns from it: agent.*'s schedule, sampled minibatches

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
        frame_stack: int = 0,
        envs_per_agent: int = 1,
    ) -> None:
        if int(capacity) < 1:
            raise ValueError(f"capacity ({capacity}) must be a positive number of transitions")
        if int(n_step) < 1:
            raise ValueError(f"n_step ({n_step}) must be >= 1 (1: one-step transitions)")
        E = int(envs_per_agent)
        if E > 1 and (int(capacity) % E or int(capacity) < E * max(int(n_step), int(frame_stack))):
            fits = max(E * max(int(n_step), int(frame_stack)), int(capacity) // E * E)
            raise ValueError(
                f"capacity ({capacity}) must be a multiple of env.num_envs ({E}) (each env keeps an equal "
                f"stretch of its agent's ring) and at least num_envs x n_step (or x the frame stack): "
                f"e.g. {fits}"
            )
        self.envs_per_agent = E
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
        if int(frame_stack) > 1:
            if tuple(obs_shape)[:1] != (int(frame_stack),):
                raise ValueError(
                    f"obs_shape {tuple(obs_shape)} does not start with frame_stack ({frame_stack})"
                )
            self.observations: WholeObservations | StackedFrames = StackedFrames(
                num_agents, self.capacity, obs_shape, obs_dtype, self.device, E
            )
        else:
            self.observations = WholeObservations(
                num_agents, self.capacity, obs_shape, obs_dtype, self.device
            )
        self.action = torch.zeros(shape, dtype=torch.int64, device=self.device)
        self.reward = torch.zeros(shape, dtype=torch.float32, device=self.device)
        self.terminated = torch.zeros(shape, dtype=torch.bool, device=self.device)
        self.truncated = torch.zeros(shape, dtype=torch.bool, device=self.device)
        # an n-step window's steps 0, 1, ..., n-1, their slots E apart and their discounts 1, gamma, ...,
        # as [n, 1, 1]
        self._window_steps = torch.arange(self.n_step, device=self.device).view(-1, 1, 1)
        self._window_offsets = self._window_steps * E
        self._window_discounts = self.gamma ** self._window_steps.to(torch.float32)
        self.history = self.observations.history * E  # slots at the old end of a full ring not sampled
        self._index_agents()
        self.pos = 0  # next slot to write
        self.size = 0
        self.written = 0  # slots written so far (E per add())
        # per row: `pos` and `written` when its agent's ring began (0: at the start, as every row until a
        # refilling population hands one to a new agent)
        self.offsets = np.zeros(num_agents, dtype=np.int64)
        self.starts = np.zeros(num_agents, dtype=np.int64)

    def _index_agents(self) -> None:
        # On the CPU, numpy views of the same storage make a write a plain array copy, several times
        # cheaper than torch.as_tensor and tensor indexing (docs/performance.md).
        self._views = (
            {name: t.numpy() for name, t in self._fields().items()} if self.device.type == "cpu" else None
        )
        # where each agent's ring starts in the flattened [K * capacity] storage, as [K, 1]
        self._ring_starts = (torch.arange(self.num_agents, device=self.device) * self.capacity).unsqueeze(-1)

    def keep_agents(self, index: np.ndarray) -> None:
        """Keep the agents at positions ``index`` (in that order): their transitions and generators."""
        rows = torch.as_tensor(index, dtype=torch.long, device=self.device)
        for name, buffer in self._fields().items():
            owner = self.observations if name in self.observations.fields() else self
            setattr(owner, name, buffer.index_select(0, rows))
        self.observations.keep_agents(index)
        self.rngs = [self.rngs[i] for i in index]
        self.num_agents = len(index)
        self.offsets, self.starts = self.offsets[index], self.starts[index]
        self._index_agents()

    def reset_row(self, row: int, sample_generator: np.random.Generator) -> None:
        """Row ``row`` now holds a new agent: an empty ring of its own that begins at the write pointer,
        sampled from ``sample_generator``. The old agent's slots stay until overwritten, never sampled."""
        self.offsets[row], self.starts[row] = self.pos, self.written
        self.rngs[row] = sample_generator
        self.observations.reset_row(row)

    def __len__(self) -> int:
        return self.size

    def row_sizes(self) -> np.ndarray:
        """Transitions each row's agent has stored, up to the capacity ``[K]``."""
        return np.minimum(self.written - self.starts, self.capacity)

    def _fields(self) -> dict[str, torch.Tensor]:
        return {
            **self.observations.fields(),
            "action": self.action,
            "reward": self.reward,
            "terminated": self.terminated,
            "truncated": self.truncated,
        }

    def add(self, obs, action, reward, next_obs, terminated, truncated, episode_end=None) -> None:
        if episode_end is None:
            episode_end = np.logical_or(terminated, truncated)
        views, K, E = self._views, self.num_agents, self.envs_per_agent
        slots = slice(self.pos, self.pos + E)

        def by_agent(x):  # [K * E, ...] -> [K, E, ...]
            x = np.asarray(x)
            return x.reshape(K, E, *x.shape[1:])

        self.observations.write(slots, by_agent(obs), by_agent(next_obs), by_agent(episode_end), views)
        for name, value in (
            ("action", action),
            ("reward", reward),
            ("terminated", terminated),
            ("truncated", truncated),
        ):
            if views is not None:
                views[name][:, slots] = by_agent(value)
            else:
                getattr(self, name)[:, slots] = torch.as_tensor(by_agent(value), device=self.device)
        self.pos = (self.pos + E) % self.capacity
        self.size = min(self.size + E, self.capacity)
        self.written += E

    @property
    def sampleable(self) -> int:
        """Slots that can be sampled: all stored ones, less the observation store's history in a full ring."""
        return self.size - (self.history if self.size == self.capacity else 0)

    def sample_indices(self, batch_size: int, rows: np.ndarray | None = None) -> np.ndarray:
        """Per-agent uniform indices ``[K, B]`` into each row's own filled part of the ring (``rows``: only
        they draw; the other rows get slot indices that are valid but meaningless). A row's ring begins at
        its offset (0 unless a refilling population handed the row to a new agent), so each row draws
        exactly what its agent would alone, rotated to where its ring begins."""
        chosen = np.arange(self.num_agents) if rows is None else rows
        sizes, history = self.row_sizes(), self.history
        full = sizes == self.capacity
        sampleable = sizes - np.where(full, history, 0)  # a full ring's oldest slots lost their history
        if (sampleable[chosen] <= 0).any():
            raise RuntimeError("cannot sample from an empty replay memory")
        draws = np.stack([self.rngs[r].integers(0, sampleable[r], batch_size) for r in chosen.tolist()])
        # the oldest slots of a full ring follow the write pointer; a row's ring begins at its offset
        base = np.where(full & (history > 0), self.pos + history, self.offsets)
        if rows is None:
            return (draws + base[:, None]) % self.capacity
        indices = np.zeros((self.num_agents, batch_size), dtype=np.int64)
        indices[chosen] = (draws + base[chosen, None]) % self.capacity
        return indices

    def gather(self, indices: np.ndarray) -> Batch:
        if self.n_step > 1:
            return self._gather_n_step(indices)
        newest = (self.pos - 1) % self.capacity
        flat = _flat_index(indices, self.capacity, self.device)  # one index for every field
        return Batch(
            self.observations.observations(indices, flat),
            _gather(self.action, indices, flat),
            _gather(self.reward, indices, flat),
            self.observations.next_observations(indices, newest, flat),
            _gather(self.terminated, indices, flat),
            _gather(self.truncated, indices, flat),
        )

    def _gather_n_step(self, indices: np.ndarray) -> Batch:
        # Torch ops on [n, K, B] tensors (the window's step first, so each op runs over contiguous rows)
        # and one flat index per window step, computed once and used for every field.
        n, capacity, (agents, batch) = self.n_step, self.capacity, indices.shape
        start = torch.from_numpy(indices).to(self.device)  # [K, B]: the sampled step t
        ahead = start + self._window_offsets  # [n, K, B]: t, t+1, ..., t+n-1, around the ring
        ahead = torch.where(ahead >= capacity, ahead - capacity, ahead)
        flat = ahead + self._ring_starts  # the same slots in the flattened storage
        reward, terminated, truncated = (
            buffer.view(-1).index_select(0, flat.view(-1)).view(n, agents, batch)
            for buffer in (self.reward, self.terminated, self.truncated)
        )
        # step t+j counts if it is stored and no earlier step of the window ended the episode
        ends = (terminated | truncated).long()
        # steps of t's env from t to its newest, t included (its slots lie E apart)
        stored = (self.pos - 1 - start) % capacity // self.envs_per_agent + 1
        counted = (self._window_steps < stored) & (ends.cumsum(0) == ends)
        n_steps = counted.sum(0)  # >= 1: step t itself always counts
        discounted = reward * counted * self._window_discounts
        last_step = (n_steps - 1).unsqueeze(0)
        last, flat_last = (ahead.gather(0, last_step)[0], flat.gather(0, last_step).view(-1))
        return Batch(
            obs=self.observations.observations(indices, flat[0].view(-1)),
            action=self.action.view(-1).index_select(0, flat[0].view(-1)).view(agents, batch),
            # summed in [K, B, n] order, as a sum over a contiguous last axis rounds
            reward=discounted.permute(1, 2, 0).contiguous().sum(-1),
            next_obs=self.observations.next_observations(
                last.cpu().numpy(), (self.pos - 1) % capacity, flat_last
            ),
            terminated=terminated.gather(0, last_step)[0],
            truncated=truncated.gather(0, last_step)[0],
            n_steps=n_steps,
        )

    def sample(self, batch_size: int, rows: np.ndarray | None = None) -> Batch:
        return self.gather(self.sample_indices(batch_size, rows))

    def update_priorities(
        self, batch: Batch, priority: torch.Tensor | None, rows: np.ndarray | None = None
    ) -> None:
        """Uniform sampling keeps no priorities."""

    def state_dict(self) -> dict:
        return {
            **{name: t.cpu() for name, t in self._fields().items()},
            **self.observations.extra_state(),
            "pos": self.pos,
            "size": self.size,
            "rng_states": [rng.bit_generator.state for rng in self.rngs],
            **(self._row_state() if self.starts.any() or self.offsets.any() else {}),  # rows' own rings
        }

    def _row_state(self) -> dict:
        return {
            "written": self.written,
            "row_offsets": torch.from_numpy(self.offsets.copy()),
            "row_starts": torch.from_numpy(self.starts.copy()),
        }

    def load_state_dict(self, state: dict) -> None:
        for name, buffer in self._fields().items():
            buffer.copy_(state[name].to(self.device))
        self.observations.load_extra_state(state)
        self.pos, self.size = int(state["pos"]), int(state["size"])
        for rng, rng_state in zip(self.rngs, state["rng_states"], strict=True):
            rng.bit_generator.state = rng_state
        # a checkpoint without rows of their own (no row was handed over): every ring began at slot 0
        self.written = int(state.get("written", state.get("env_steps", self.size)))
        self.offsets = state["row_offsets"].numpy().copy() if "row_offsets" in state else self.offsets * 0
        self.starts = state["row_starts"].numpy().copy() if "row_starts" in state else self.starts * 0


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

    def update(self, leaves: np.ndarray, values: np.ndarray, trees: np.ndarray | None = None) -> None:
        """Set leaves ``[K, M]`` to ``values``, then recompute their ancestors (repeated leaves are fine);
        ``trees``: only these trees, ``leaves`` and ``values`` then ``[len(trees), M]``."""
        rows = self._rows if trees is None else np.asarray(trees).reshape(-1, 1)
        node = leaves + self.size
        self.nodes[rows, node] = values
        for _ in range(self.depth):
            node = node // 2
            self.nodes[rows, node] = self.nodes[rows, 2 * node] + self.nodes[rows, 2 * node + 1]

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


@register("replay")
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
        frame_stack: int = 0,
        envs_per_agent: int = 1,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(
            capacity,
            num_agents,
            obs_shape,
            obs_dtype,
            device,
            sample_generators,
            n_step,
            gamma,
            frame_stack,
            envs_per_agent,
        )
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
        self.env_steps = 0  # env steps of each agent (E per add() call)

    @property
    def beta(self) -> float:
        return self.beta_start + (1.0 - self.beta_start) * min(1.0, self.env_steps / self.beta_steps)

    def row_beta(self, row: int) -> float:
        """beta on row ``row``'s own clock (its agent's env steps)."""
        steps = self.written - int(self.starts[row])
        return self.beta_start + (1.0 - self.beta_start) * min(1.0, steps / self.beta_steps)

    def _local(self, slots: np.ndarray) -> np.ndarray:
        """Physical slots ``[K, M]`` -> each row's own ring positions (the sum trees are kept in those,
        so a row's tree is exactly the one its agent would have alone)."""
        return (slots - self.offsets[:, None]) % self.capacity

    def add(self, obs, action, reward, next_obs, terminated, truncated, episode_end=None) -> None:
        E = self.envs_per_agent
        slots = self._local(np.broadcast_to(self.pos + np.arange(E), (self.num_agents, E)))
        super().add(obs, action, reward, next_obs, terminated, truncated, episode_end)
        self.tree.update(slots, np.broadcast_to(self.max_priority[:, None] ** self.alpha, slots.shape))
        history = self.history
        if history:  # in a row whose own ring is full, the oldest slots lost part of their frame stack
            full = np.flatnonzero(self.row_sizes() == self.capacity)
            if full.size:
                oldest = (self.pos + np.arange(history) - self.offsets[full, None]) % self.capacity
                self.tree.update(oldest, np.zeros(oldest.shape), trees=full)
        self.env_steps += E

    def sample_indices(self, batch_size: int, rows: np.ndarray | None = None) -> np.ndarray:
        """Physical slots ``[K, B]``; ``self._sampled_local`` keeps the same draws in ring positions."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay memory")
        # rows that do not learn now keep their generators still (prefix 0: leaf 0, never used)
        chosen = np.arange(self.num_agents) if rows is None else rows
        u = np.stack([self.rngs[r].random(batch_size) for r in chosen.tolist()])
        prefix = np.zeros((self.num_agents, batch_size))
        prefix[chosen] = (np.arange(batch_size) + u) / batch_size * self.tree.total()[chosen, None]
        # (float round-off at the very end of a tree: never past the row's last stored slot)
        local = np.minimum(self.tree.find(prefix), np.maximum(self.row_sizes(), 1)[:, None] - 1)
        self._sampled_local = local
        return (local + self.offsets[:, None]) % self.capacity

    def importance_weights(self, indices: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(N P(i))^-beta for the sampled ring positions ``[K, B]``, divided by each agent's largest in
        the batch, each row on its own clock (N: its transitions; beta: at its agent's env steps). Rows
        that share beta are computed together."""
        chosen = np.arange(self.num_agents) if rows is None else rows
        weights = np.ones(indices.shape)  # rows that do not learn now: unused
        probs = self.tree.leaves(indices) / self.tree.total()[:, None]
        sizes, betas = self.row_sizes(), [self.row_beta(r) for r in chosen.tolist()]
        for beta in dict.fromkeys(betas):
            group = chosen[[b == beta for b in betas]]
            row = (sizes[group, None] * probs[group]) ** -beta
            weights[group] = row / row.max(axis=1, keepdims=True)
        return weights

    def sample(self, batch_size: int, rows: np.ndarray | None = None) -> Batch:
        indices = self.sample_indices(batch_size, rows)
        local = self._sampled_local
        weights = self.importance_weights(local, rows)
        return self.gather(indices)._replace(
            weights=torch.as_tensor(weights, dtype=torch.float32, device=self.device), indices=local
        )

    def update_priorities(
        self, batch: Batch, priority: torch.Tensor | None, rows: np.ndarray | None = None
    ) -> None:
        """New priorities of the sampled ring positions, for every row or only ``rows``."""
        if batch.indices is None or priority is None:
            return
        new = priority.detach().abs().cpu().double().numpy() + self.eps
        if rows is None:
            self.tree.update(batch.indices, new**self.alpha)
            self.max_priority = np.maximum(self.max_priority, new.max(axis=1))
            return
        self.tree.update(batch.indices[rows], new[rows] ** self.alpha, trees=rows)
        self.max_priority[rows] = np.maximum(self.max_priority[rows], new[rows].max(axis=1))

    def reset_row(self, row: int, sample_generator: np.random.Generator) -> None:
        super().reset_row(row, sample_generator)
        self.tree.nodes[row] = 0.0
        self.max_priority[row] = 1.0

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
