"""The env options: a spec per option, which makes an env and the vector env of a population.

Interface: ``EnvSpec`` (Gymnasium's registered envs; ``make(render_mode)``, ``make_vector(num_agents)``,
``training_env(agent)``, ``video_fps(env)``, ``frame_stack``, ``learning_terminated(terminated, info)``),
``MinAtarSpec`` (MinAtar, extra ``minatar``; its envs seeded through ``Seed32``) and ``AtariSpec``
(ale-py with Nature DQN's preprocessing, extra ``atari``), registered as ``dqnrepro.envs.EnvSpec``,
``dqnrepro.envs.MinAtarSpec`` and ``dqnrepro.envs.AtariSpec``, the names configs and settings hashes
know them by; ``_require_package`` (an optional extra's module, or an ``EnvError`` saying how to
install it). ``EnvSpec`` is the env family's interface.
"""

from __future__ import annotations

import functools
import importlib
import os
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from dqnrepro.envs.env_error import EnvError
from dqnrepro.envs.episode_state import StateByReplay, unkept_state
from dqnrepro.envs.wrappers import LifeLossSignal, StepsWhileActive, check_spaces, flat_observations
from dqnrepro.registry import declare_interface, register


@dataclass
@register("env", name="dqnrepro.envs.EnvSpec")
class EnvSpec:
    id: str
    # Episode return at or above which an episode counts as a success (CartPole: its maximum, 500).
    success_score: float
    # Greedy evaluation return at or above which the task counts as solved (Gymnasium's threshold).
    solved_score: float
    max_episode_steps: int | None = None  # None keeps the env's own time limit
    kwargs: dict[str, Any] = field(default_factory=dict)
    # E, the envs each agent acts in at once: one forward per agent over its E observations, E
    # transitions per loop iteration into its replay; every count (budget, periods) sums its E envs
    num_envs: int = 1

    def __post_init__(self) -> None:
        if int(self.num_envs) < 1:
            raise EnvError(f"env.num_envs ({self.num_envs}) must be >= 1 (the envs each agent acts in)")
        self.num_envs = int(self.num_envs)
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

    def make(self, render_mode: str | None = None) -> gym.Env:
        if render_mode == "rgb_array":  # off-screen: pygame's SDL needs no display (and says so otherwise)
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        # only when recording: an env registered without a render_mode argument must still work
        rendering: dict[str, Any] = {"render_mode": render_mode} if render_mode else {}
        env = gym.make(self.id, max_episode_steps=self.max_episode_steps, **rendering, **self.kwargs)
        env = flat_observations(self.id, env)
        check_spaces(self.id, env.observation_space, env.action_space)
        return StateByReplay(env) if unkept_state(env) else env

    def video_fps(self, env: gym.Env) -> float:
        """Frames per second of a recorded episode (one frame per agent step): the env's own rate."""
        return float(env.metadata.get("render_fps") or 30)

    def training_env(self, agent: int) -> gym.Env:
        return StepsWhileActive(self.make(), agent)

    def make_vector(self, num_agents: int) -> gym.vector.VectorEnv:
        """Agent k's ``num_envs`` envs at ``k * E`` to ``k * E + E - 1``."""
        E = self.num_envs
        envs = gym.vector.SyncVectorEnv(
            [functools.partial(self.training_env, i // E) for i in range(num_agents * E)],
            autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
        )
        return envs

    @property
    def frame_stack(self) -> int:
        return 0

    def learning_terminated(self, terminated: np.ndarray, info: dict) -> np.ndarray:
        return terminated


def _require_package(module: str, extra: str, env_id: str) -> Any:
    try:
        return importlib.import_module(module)
    except ImportError:
        raise EnvError(
            f"env.id ({env_id!r}) needs the package {module.split('.')[0]!r}: install the optional extra, "
            f"`pip install -e '.[{extra}]'` (make install includes it)"
        ) from None


@register("env", name="dqnrepro.envs.MinAtarSpec")
class MinAtarSpec(EnvSpec):
    """MinAtar (Young & Tian 2019): Breakout, SpaceInvaders, Asterix, Freeway, Seaquest on a 10x10 grid,
    observations ``[10, 10, C]`` of 0/1 channels (channels last). The ``minatar`` package is GPL-3.0, so
    it is an optional extra. ``kwargs`` reach MinAtar's ``Environment`` (``sticky_action_prob``: 0.1 by
    default, as in the paper; ``difficulty_ramping``: True).
    """

    def __post_init__(self) -> None:
        minatar_gym = _require_package("minatar.gym", "minatar", self.id)
        if not any(k.startswith("MinAtar/") for k in gym.registry):
            minatar_gym.register_envs()
        if self.id not in gym.registry:
            games = ", ".join(
                sorted(k for k in gym.registry if k.startswith("MinAtar/") and k.endswith("v1"))
            )
            raise EnvError(f"env.id ({self.id!r}) is not a MinAtar game; choose one of {games}")
        super().__post_init__()

    def make(self, render_mode: str | None = None) -> gym.Env:
        return Seed32(super().make(render_mode))

    def video_fps(self, env: gym.Env) -> float:
        return 10.0  # MinAtar declares no rate; its games are designed for about this many steps a second


class Seed32(gym.Wrapper):
    """MinAtar seeds a legacy numpy RandomState, which takes 32-bit seeds only: fold larger ones."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.env.reset(seed=None if seed is None else seed % 2**32, options=options)


@register("env", name="dqnrepro.envs.AtariSpec")
class AtariSpec(EnvSpec):
    """An Atari 2600 game through ale-py (ROMs ship with it) with Nature DQN's preprocessing (Mnih et
    al. 2015), built from Gymnasium's wrappers: up to ``noop_max`` no-op actions after a reset, action
    repeat ``frame_skip`` with the max over the last two frames, 84x84 grey frames, a stack of
    ``stack`` frames (zero frames before an episode's first, as DeepMind's replay pads). A lost life is
    terminal for learning when ``terminal_on_life_loss`` (training only: the game goes on, and
    evaluation plays whole games). Reward clipping is the ``reward_clip`` group's job (Nature: ``sign``).
    ``max_episode_steps`` counts agent steps; ALE's own limit is ``max_num_frames_per_episode`` frames.
    """

    def __init__(
        self,
        id: str,
        success_score: float,
        solved_score: float,
        max_episode_steps: int | None = None,
        kwargs: dict[str, Any] | None = None,
        num_envs: int = 1,
        noop_max: int = 30,
        frame_skip: int = 4,
        screen_size: int = 84,
        stack: int = 4,
        terminal_on_life_loss: bool = True,
    ) -> None:
        for key, value, least in (
            ("noop_max", noop_max, 0),
            ("frame_skip", frame_skip, 1),
            ("screen_size", screen_size, 8),
            ("stack", stack, 1),
        ):
            if int(value) < least:
                raise EnvError(f"env.{key} ({value}) must be >= {least}")
        self.noop_max, self.frame_skip, self.screen_size = int(noop_max), int(frame_skip), int(screen_size)
        self.stack, self.terminal_on_life_loss = int(stack), bool(terminal_on_life_loss)
        self.ale = _require_package("ale_py", "atari", id)
        gym.register_envs(self.ale)
        super().__init__(id, success_score, solved_score, max_episode_steps, dict(kwargs or {}), num_envs)

    def make(self, render_mode: str | None = None) -> gym.Env:
        # the wrapper repeats actions itself, so ALE must not (frameskip=1); render_mode="rgb_array"
        # renders the game's own 210x160 colour screen, not the agent's 84x84 grey frames
        rendering: dict[str, Any] = {"render_mode": render_mode} if render_mode else {}
        env = gym.make(self.id, frameskip=1, **rendering, **self.kwargs)
        env = gym.wrappers.AtariPreprocessing(
            env,
            noop_max=self.noop_max,
            frame_skip=self.frame_skip,
            screen_size=self.screen_size,
            terminal_on_life_loss=False,  # a lost life must not reset the game: see LifeLossSignal
            grayscale_obs=True,
            scale_obs=False,  # uint8 frames; the network scales them
        )
        env = LifeLossSignal(env)
        if self.max_episode_steps is not None:  # agent steps: the limit sits above the action repeat
            env = gym.wrappers.TimeLimit(env, self.max_episode_steps)
        if self.stack > 1:
            env = gym.wrappers.FrameStackObservation(env, self.stack, padding_type="zero")
        check_spaces(self.id, env.observation_space, env.action_space)
        return env

    @property
    def frame_stack(self) -> int:
        return self.stack if self.stack > 1 else 0

    def video_fps(self, env: gym.Env) -> float:
        # one frame per agent step, which lasts frame_skip of the console's 60 frames a second
        return 60.0 / self.frame_skip

    def learning_terminated(self, terminated: np.ndarray, info: dict) -> np.ndarray:
        if not self.terminal_on_life_loss or "life_lost" not in info:
            return terminated
        return terminated | (info["life_lost"] & info["_life_lost"])


declare_interface("env", EnvSpec)
