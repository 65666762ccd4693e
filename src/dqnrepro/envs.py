"""Environments: a Gymnasium env spec per option, and a vector env of one copy per agent.

Interface: ``EnvSpec.make_vector(num_envs)`` -> a Gymnasium vector env with same-step autoreset, so
the true final observation of every episode reaches the replay (``info["final_obs"]``);
``EnvSpec.make()`` -> one env, for evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from dqnrepro.config import ConfigError


class EnvError(ConfigError):
    """An environment that cannot be used (unknown id, unsupported spaces)."""


@dataclass
class EnvSpec:
    id: str
    # Episode return at or above which an episode counts as a success (CartPole: its maximum, 500).
    success_score: float
    # Greedy evaluation return at or above which the task counts as solved (Gymnasium's threshold).
    solved_score: float
    max_episode_steps: int | None = None  # None keeps the env's own time limit
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        try:
            gym.spec(self.id)
        except gym.error.Error as err:
            known = ", ".join(sorted(k for k in gym.registry if "/" not in k)[:12])
            raise EnvError(
                f"env.id ({self.id!r}) is not a registered Gymnasium environment ({err}); e.g. {known}, ..."
            ) from None
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise EnvError(f"env.max_episode_steps ({self.max_episode_steps}) must be >= 1 or null")
        self.kwargs = dict(self.kwargs)

    def make(self) -> gym.Env:
        env = gym.make(self.id, max_episode_steps=self.max_episode_steps, **self.kwargs)
        check_spaces(self.id, env.observation_space, env.action_space)
        return env

    def make_vector(self, num_envs: int) -> gym.vector.VectorEnv:
        envs = gym.vector.SyncVectorEnv(
            [self.make for _ in range(num_envs)],
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        )
        return envs


def check_spaces(env_id: str, observation_space: gym.Space, action_space: gym.Space) -> None:
    if not isinstance(action_space, gym.spaces.Discrete):
        raise EnvError(
            f"env.id ({env_id!r}) has action space {action_space}; DQN needs a Discrete action space "
            "(choose e.g. CartPole-v1, Acrobot-v1, MountainCar-v0)"
        )
    if not isinstance(observation_space, gym.spaces.Box):
        raise EnvError(f"env.id ({env_id!r}) has observation space {observation_space}; dqnrepro needs a Box")


def final_observations(next_obs: np.ndarray, done: np.ndarray, info: dict) -> np.ndarray:
    """The observation each agent actually reached: the final one where an episode just ended.

    With same-step autoreset the vector env already returns the next episode's first observation
    for finished envs and puts the true last observation in ``info["final_obs"]``.
    """
    if not done.any():
        return next_obs
    real = next_obs.copy()
    for k in np.flatnonzero(info["_final_obs"]):
        real[k] = info["final_obs"][k]
    return real
