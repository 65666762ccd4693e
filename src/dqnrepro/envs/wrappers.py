"""What wraps the envs dqnrepro trains in, and the vector env's helpers.

Interface: ``LifeLossSignal`` (Atari: ``info["life_lost"]``), ``StepsWhileActive`` and
``step_only_active(envs, active)`` (an agent's envs step only while it trains), ``flat_observations``
(any observation that flattens to a vector, as a float32 Box; ``FLATTENED``: the spaces that do),
``check_spaces`` (a Discrete action space and a Box observation, or an ``EnvError``) and
``final_observations(next_obs, done, info)`` (the observation an episode really ended on, under
same-step autoreset).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from dqnrepro.envs.env_error import EnvError


class LifeLossSignal(gym.Wrapper):
    """Adds ``info["life_lost"]``: the game's life counter fell this step (the episode goes on)."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.lives = self.env.unwrapped.ale.lives()
        return obs, {**info, "life_lost": False}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        lives = self.env.unwrapped.ale.lives()
        lost, self.lives = lives < self.lives, lives
        return obs, reward, terminated, truncated, {**info, "life_lost": lost}


class StepsWhileActive(gym.Wrapper):
    """Steps agent ``agent``'s env only while the agent is active (``active[agent]``: the
    population's own array, bound by ``step_only_active``). The env of an agent that waits for a row or
    has finished answers at once instead: a zero observation, no reward, no episode end, all of which
    the loop ignores (nothing of that agent is stored, learnt or logged). A queued agent's env is reset
    with its seed when it takes its row. Not part of the checkpointed env state (the population's
    ``active`` is)."""

    def __init__(self, env: gym.Env, agent: int) -> None:
        super().__init__(env)
        self.agent = agent
        self.active: np.ndarray | None = None  # unbound: always steps
        space = env.observation_space
        assert isinstance(space, gym.spaces.Box)
        self._idle_obs = np.zeros(space.shape, dtype=space.dtype)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        if self.active is None or self.active[self.agent]:
            return self.env.step(action)
        return self._idle_obs, 0.0, False, False, {}


def step_only_active(envs: gym.vector.VectorEnv, active: np.ndarray) -> None:
    """From now on each of ``envs`` (from ``make_vector``) steps only while ``active[agent]``."""
    for env in envs.envs:  # type: ignore[attr-defined]
        env.active = active


FLATTENED = (gym.spaces.Discrete, gym.spaces.MultiDiscrete, gym.spaces.MultiBinary)


def flat_observations(env_id: str, env: gym.Env) -> gym.Env:
    """Any observation that flattens to a vector, as a float32 Box: Discrete as a one-hot, MultiDiscrete as
    its one-hots side by side, MultiBinary as 0/1 (Gymnasium's ``FlattenObservation``); a Box of any
    numeric dtype as it is (so every Box env observes exactly as before). Dict and Tuple spaces are
    refused by name: their parts mean different things, which one flat vector would hide."""
    space = env.observation_space
    if isinstance(space, gym.spaces.Box):
        return env
    if isinstance(space, FLATTENED):
        return gym.wrappers.DtypeObservation(gym.wrappers.FlattenObservation(env), np.float32)
    raise EnvError(
        f"env.id ({env_id!r}) has observation space {space}; dqnrepro takes a Box, Discrete, MultiDiscrete "
        "or MultiBinary observation. Register an env of your own package that flattens it as its parts "
        "mean (gymnasium.wrappers.FlattenObservation, say) and name it in an env option (docs/extending.md)"
    )


def check_spaces(env_id: str, observation_space: gym.Space, action_space: gym.Space) -> None:
    if not isinstance(action_space, gym.spaces.Discrete):
        raise EnvError(
            f"env.id ({env_id!r}) has action space {action_space}; DQN needs a Discrete action space "
            "(choose e.g. CartPole-v1, Acrobot-v1, MountainCar-v0)"
        )
    if not isinstance(observation_space, gym.spaces.Box):  # flat_observations has made any other a Box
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
