"""What a job will hold in memory, estimated before anything is allocated, against what the machine has.

The estimate counts the replay (observations, actions, rewards, flags, PER's sum trees), the learner
(online and target weights, gradients, up to three optimiser states, all per agent) and the peak of
writing one agent's checkpoint (a copy of its replay rows when the population has several agents),
and, with ``eval.video``, the frames of one agent's final evaluation, which wait in memory until its
GIFs are written (``video_bytes``: frames x the size of one as it is kept x ``VIDEO_COPIES``).
A job that would need more than ``max_memory_fraction`` of the available memory is refused, naming
the keys that set the big terms. Available: MemAvailable, or the cgroup's limit less its usage when
lower (cgroup v2's memory.max or v1's memory.limit_in_bytes); on CUDA, the device's free memory.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig

from dqnrepro.config.components import build
from dqnrepro.config.schema import TopLevel
from dqnrepro.errors import ConfigError

LEARNER_COPIES = 6  # online, target, gradient and three optimiser states (Adam with amsgrad)
# the recorded frames, and what writing one GIF holds beside them (Pillow's RGB copy, 4 bytes a pixel, and
# the indexed one): 3,000 CartPole-sized frames kept at 300x200 (540 MB) took a job's peak from 0.33 to
# 1.10 GB (x1.4), measured on an AMD EPYC
VIDEO_COPIES = 1.5


def video_bytes(frame_bytes: int, settings: TopLevel) -> int:
    """What one agent's recorded final evaluation holds at its peak (0 without ``eval.video``)."""
    e = settings.eval
    if not e.video:
        return 0
    return int(min(e.video_episodes, e.episodes) * e.video_max_frames * frame_bytes * VIDEO_COPIES)


def replay_bytes(
    cfg: DictConfig, num_agents: int, obs_shape: Sequence[int], itemsize: int, frames: int
) -> int:
    capacity = int(cfg.replay.get("capacity", 0))
    if "num_steps" in cfg.replay:  # a rollout store (replay=rollout): one rollout of each env
        capacity = int(cfg.replay.num_steps) * int(cfg.env.get("num_envs", 1))
    obs = math.prod(obs_shape) * itemsize
    per_slot = (math.prod(obs_shape[1:]) * itemsize + 2) if frames else 2 * obs  # one frame, or obs and next
    per_slot += 8 + 4 + 1 + 1  # action, reward, terminated, truncated
    trees = 2 * (1 << max(1, math.ceil(math.log2(max(capacity, 2))))) * 8 if "alpha" in cfg.replay else 0
    return num_agents * (capacity * per_slot + trees)


def network_parameters(
    cfg: DictConfig, obs_shape: Sequence[int], n_actions: int, head: Mapping[str, int] | None = None
) -> int:
    """Parameters of one agent's network, counted on the meta device (nothing allocated)."""
    with torch.device("meta"):
        network = build(
            cfg, "network", obs_shape=tuple(obs_shape), n_actions=n_actions, num_agents=1, **(head or {})
        )
    return sum(p.numel() for p in network.parameters())


CGROUP = Path("/sys/fs/cgroup")
# cgroup v2's limit and usage files, then v1's memory controller's (v1 says "no limit" with a huge number)
CGROUP_FILES = (
    ("memory.max", "memory.current"),
    ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes"),
)


def available_bytes(device: torch.device, cgroup: Path = CGROUP) -> int:
    if device.type == "cuda":
        return int(torch.cuda.mem_get_info(device)[0])
    free = _meminfo_available()
    for limit_file, usage_file in CGROUP_FILES:
        try:
            limit = (cgroup / limit_file).read_text().strip()
            if limit != "max" and int(limit) < 1 << 60:
                free = min(free, int(limit) - int((cgroup / usage_file).read_text()))
        except (OSError, ValueError):
            continue
    return free


def _meminfo_available() -> int:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 1 << 62  # unknown: do not refuse


def check_memory(
    cfg: DictConfig,
    settings: TopLevel,
    obs_shape: Sequence[int],
    obs_dtype: np.dtype,
    n_actions: int,
    frames: int,
    head: Mapping[str, int] | None = None,
    video: int = 0,
) -> int:
    """Refuse a job whose estimate (``video``: ``video_bytes``) exceeds what the machine can give it;
    returns the estimate (bytes)."""
    K = settings.rows  # the rows held at once (population_size; the other seeds queue)
    replay = replay_bytes(cfg, K, obs_shape, np.dtype(obs_dtype).itemsize, frames)
    learner = LEARNER_COPIES * 4 * K * network_parameters(cfg, obs_shape, n_actions, head)
    checkpoint_copy = replay // K if K > 1 else 0
    needed = replay + learner + checkpoint_copy + video
    device = torch.device(settings.device)
    have = available_bytes(device)
    if needed > settings.max_memory_fraction * have:
        gib = 2**30
        videos = (
            f"; videos {video / gib:.1f} GiB: eval.video_episodes x eval.video_max_frames frames"
            if video
            else ""
        )
        raise ConfigError(
            f"this job needs about {needed / gib:.1f} GiB (replay {replay / gib:.1f} GiB: replay.capacity "
            f"{cfg.replay.get('capacity')} x {K} rows; networks and optimiser {learner / gib:.1f} GiB: "
            f"network.* x {K} rows{videos}) but {device.type} has {have / gib:.1f} GiB available and "
            f"max_memory_fraction is {settings.max_memory_fraction}: lower replay.capacity, num_seeds, "
            "population_size (rows trained at once; the other seeds queue), the network's size or the "
            "videos' frames, or raise max_memory_fraction if you know better"
        )
    return needed
