"""How a replay memory keeps its observations, one store per shape, and the slot gathers they share.

Interface: ``WholeObservations`` (``obs`` and ``next_obs`` per slot, as they are) and ``StackedFrames``
(stacked frames, Atari's, kept as one frame per slot and the stacks rebuilt), each with ``fields()``,
``write(slots, obs, next_obs, episode_end, views)``, ``observations(indices)``,
``next_observations(indices, newest)``, ``keep_agents``, ``reset_row``, ``extra_state`` /
``load_extra_state`` and ``history`` (slots at the old end of a full ring that cannot be sampled);
``flat_index(indices, capacity, device)`` (slots ``[K, ...]`` as one index into the flattened
``[K * capacity]`` storage) and ``gather_slots(buffer, indices, flat)`` (each agent's slots of a buffer).
"""

from __future__ import annotations

import numpy as np
import torch


def flat_index(indices: np.ndarray, capacity: int, device: torch.device) -> torch.Tensor:
    """Indices ``[K, ...]`` into each agent's ring as one index into the flattened ``[K * capacity]`` axis."""
    rows = np.arange(indices.shape[0], dtype=np.int64).reshape(-1, *[1] * (indices.ndim - 1)) * capacity
    return torch.from_numpy((indices + rows).reshape(-1)).to(device)


def gather_slots(buffer: torch.Tensor, indices: np.ndarray, flat: torch.Tensor | None = None) -> torch.Tensor:
    """``buffer[k, indices[k, ...]]`` for a buffer ``[K, capacity, ...]``; ``flat`` if already computed."""
    if flat is None:
        flat = flat_index(indices, buffer.shape[1], buffer.device)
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
        return gather_slots(self.obs, indices, flat)

    def next_observations(
        self, indices: np.ndarray, newest: int, flat: torch.Tensor | None = None
    ) -> torch.Tensor:
        return gather_slots(self.next_obs, indices, flat)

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
        frames = gather_slots(self.frames, (indices[..., None] - back) % capacity)  # [K, B, S, *frame]
        # the frame d steps back belongs to the episode if none of the d newer steps starts one
        starts = gather_slots(self.first, (indices[..., None] - np.arange(self.history) * E) % capacity)
        blocked = torch.cat([torch.zeros_like(starts[..., :1]), starts.cumsum(-1) > 0], -1)  # by d
        keep = ~blocked.flip(-1)  # in stack order (oldest first)
        return frames * keep.view(*keep.shape, *[1] * (frames.dim() - keep.dim())).to(frames.dtype)

    def next_observations(
        self, indices: np.ndarray, newest: int, flat: torch.Tensor | None = None
    ) -> torch.Tensor:
        capacity, E = self.frames.shape[1], self.stride
        stacks = self.observations(indices)
        following = gather_slots(self.frames, (indices + E) % capacity)  # its env's next slot's frame
        is_newest = torch.from_numpy((newest - indices) % capacity < E).to(self.device)  # the last write
        if is_newest.any():
            latest = gather_slots(self.latest_next, indices % E)  # [K, B, *frame]: each slot's env's
            following = torch.where(
                is_newest.view(*is_newest.shape, *[1] * (following.dim() - 2)), latest, following
            )
        ended = gather_slots(self.ended, indices).cpu().numpy()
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
