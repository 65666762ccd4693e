"""The uniform replay memory: a ring of each agent's last transitions, sampled uniformly.

Interface: ``UniformReplay`` (``replay=uniform``; registered as ``dqnrepro.replay.UniformReplay``, the
name configs and settings hashes know it by): ``add``, ``sample(batch_size, rows)``,
``sample_indices`` and ``gather`` (the two halves of ``sample``, which prioritized replay reuses),
``update_priorities`` (nothing to update), ``row_sizes``, ``keep_agents``, ``reset_row``,
``state_dict`` / ``load_state_dict``; n-step transitions (``n_step``) and one frame per slot
(``frame_stack``, through ``observations.StackedFrames``) are options of it. Its ``collector`` is
``collectors.ReplayCollector``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dqnrepro.collectors import ReplayCollector
from dqnrepro.registry import register
from dqnrepro.replay.interface import Batch
from dqnrepro.replay.observations import StackedFrames, WholeObservations, flat_index, gather_slots


@register("replay", name="dqnrepro.replay.UniformReplay")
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
        flat = flat_index(indices, self.capacity, self.device)  # one index for every field
        return Batch(
            self.observations.observations(indices, flat),
            gather_slots(self.action, indices, flat),
            gather_slots(self.reward, indices, flat),
            self.observations.next_observations(indices, newest, flat),
            gather_slots(self.terminated, indices, flat),
            gather_slots(self.truncated, indices, flat),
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
