"""Reward transforms applied to what the replay stores, never to the logged episode return.

Interface: ``transform(reward: np.ndarray) -> np.ndarray`` (float32, same shape).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dqnrepro.registry import declare_interface, register


@runtime_checkable
class RewardTransform(Protocol):
    def transform(self, reward: np.ndarray) -> np.ndarray: ...


declare_interface("reward_clip", RewardTransform)


@register("reward_clip")
class NoClip:
    """Rewards as the environment gives them."""

    def transform(self, reward: np.ndarray) -> np.ndarray:
        return np.asarray(reward, dtype=np.float32)


@register("reward_clip")
class ClipReward:
    """Clip to [low, high] (Dopamine's reading of DQN's reward clipping)."""

    def __init__(self, low: float = -1.0, high: float = 1.0) -> None:
        if low > high:
            raise ValueError(f"low ({low}) must be <= high ({high})")
        self.low, self.high = float(low), float(high)

    def transform(self, reward: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(reward, dtype=np.float32), self.low, self.high)


@register("reward_clip")
class SignReward:
    """Keep only the sign, {-1, 0, +1} (Mnih et al. 2015; CleanRL's and SB3's Atari wrappers)."""

    def transform(self, reward: np.ndarray) -> np.ndarray:
        return np.sign(np.asarray(reward, dtype=np.float32))
