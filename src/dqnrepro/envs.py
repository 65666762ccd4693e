"""Environments: a Gymnasium env spec per option, and a vector env of ``num_envs`` copies per agent.

Interface: ``EnvSpec.make_vector(num_agents)`` -> a Gymnasium vector env of ``num_agents * num_envs``
envs, agent k's E envs at ``k * E ... k * E + E - 1`` (``env_seeds`` seeds them from the agent's env
stream), with same-step autoreset, so the true final observation of every episode reaches the replay
(``info["final_obs"]``), whose envs ``step_only_active`` makes skip agents that are not training;
``EnvSpec.make(render_mode)`` -> one env, for evaluation (``"rgb_array"`` when its episodes are
recorded; ``video_fps`` -> their frame rate); ``frame_stack`` -> how many frames each observation
stacks (0: none; the replay then keeps one frame per transition); ``learning_terminated(terminated,
info)`` -> what the learner treats as terminal (Atari: also a lost life, in training only).

Options: Gymnasium's classic control and toy text (``EnvSpec``), MinAtar (``MinAtarSpec``, optional
extra ``minatar``) and Atari through ale-py with Nature DQN's preprocessing (``AtariSpec``, extra
``atari``). Any observation that flattens to a vector is seen as one (``flat_observations``: Discrete as
a one-hot, MultiDiscrete, MultiBinary; a Box of any dtype as it is); Dict and Tuple are refused by name.
An env's state goes into a checkpoint as tensors and plain values (``env_state``); one that holds what
cannot be (a physics engine's world) is kept by replaying its episode (``StateByReplay``).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import os
from collections import deque
from dataclasses import dataclass, field
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch

from dqnrepro.config import ConfigError
from dqnrepro.registry import declare_interface, register


class EnvError(ConfigError):
    """An environment that cannot be used (unknown id, unsupported spaces)."""


@dataclass
@register("env")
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


@register("env")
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


@register("env")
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


# --- env state for checkpoints: what a resumed run needs to continue the very same episodes.
# Captured as tensors, numbers, strings and lists/dicts of them, so a checkpoint still loads with
# torch.load(weights_only=True): the plain attributes of every wrapper and of the env (arrays, numpy
# generators, counters), MinAtar's game objects, and ALE's emulator state (with its RNG).
_SKIP = object()
_NOT_STATE = {
    "env",
    "spec",
    "metadata",
    "observation_space",
    "action_space",
    "single_observation_space",
    "single_action_space",
    "_action_space",
    "_observation_space",
    "_metadata",
    "_cached_spec",
    "_saved_kwargs",  # a wrapper's constructor arguments (gymnasium.utils.RecordConstructorArgs)
}
_OBJECT_MODULES = ("minatar",)  # third-party objects whose attributes are the game's state


def _plain(value: Any, depth: int) -> Any:
    if isinstance(value, np.generic):  # first: numpy's float64 is a float, which weights_only cannot load
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            return _SKIP
        try:
            return {"__ndarray__": torch.from_numpy(value.copy())}
        except TypeError:  # bytes, str, datetimes: their raw bytes as uint8 with their dtype and shape
            raw = (
                torch.frombuffer(bytearray(value.tobytes()), dtype=torch.uint8)
                if value.nbytes
                else torch.zeros(0, dtype=torch.uint8)
            )
            return {"__raw_ndarray__": raw, "dtype": value.dtype.str, "shape": list(value.shape)}
    if isinstance(value, np.random.Generator):
        return {"__generator__": value.bit_generator.state}
    if isinstance(value, np.random.RandomState):
        name, key, pos, has_gauss, gauss = cast(tuple, value.get_state(legacy=True))
        return {"__random_state__": [name, torch.from_numpy(key.astype(np.int64)), pos, has_gauss, gauss]}
    if isinstance(value, (list, tuple, deque)):
        items = [_plain(v, depth) for v in value]
        if any(i is _SKIP for i in items):
            return _SKIP
        kind = (
            "__deque__"
            if isinstance(value, deque)
            else "__tuple__"
            if isinstance(value, tuple)
            else "__list__"
        )
        return {kind: items, "maxlen": getattr(value, "maxlen", None)}
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        entries = {k: _plain(v, depth) for k, v in value.items()}
        return _SKIP if any(v is _SKIP for v in entries.values()) else {"__dict__": entries}
    if isinstance(value, dict) and all(
        isinstance(k, (int, np.integer)) for k in value
    ):  # e.g. a table P[s][a]
        pairs = [[int(k), _plain(v, depth)] for k, v in value.items()]
        return _SKIP if any(v is _SKIP for _, v in pairs) else {"__int_keys__": pairs}
    if depth < 4 and type(value).__module__.startswith(_OBJECT_MODULES) and hasattr(value, "__dict__"):
        return {"__object__": _attributes(value, depth + 1)}
    return _SKIP


def _is_render_object(value: Any) -> bool:
    """Drawing state (pygame surfaces and clocks, alone or in lists and dicts): made again by the next
    render, never part of an episode's state."""
    if isinstance(value, (list, tuple)) and value:
        return all(_is_render_object(v) for v in value)
    if isinstance(value, dict) and value:
        return all(_is_render_object(v) for v in value.values())
    return type(value).__module__.split(".")[0] == "pygame"


def _is_code(value: Any) -> bool:
    """A function, method or class held by a wrapper (``FlattenObservation.func``, a dtype): how it
    works, fixed at its construction, never what happened in an episode."""
    return callable(value) and (inspect.isroutine(value) or inspect.isclass(value))


def _unkept(obj: Any) -> list[str]:
    """The attributes of one layer a checkpoint cannot keep (render objects aside; an emulator's layer,
    whose state ALE serialises whole, has none)."""
    if hasattr(getattr(obj, "ale", None), "cloneState"):
        return []
    names = []
    for name, value in vars(obj).items():
        if (
            name in _NOT_STATE
            or name == "ale"
            or value is None
            or _is_render_object(value)
            or _is_code(value)
        ):
            continue
        if _plain(value, 0) is _SKIP:
            names.append(f"{type(obj).__name__}.{name} ({type(value).__name__})")
    return names


def unkept_state(env: gym.Env) -> list[str]:
    """What of ``env``'s state (every layer) a checkpoint cannot keep as tensors and plain values."""
    return [name for layer in _layers(env) for name in _unkept(layer)]


class StateByReplay(gym.Wrapper):
    """For an env whose state a checkpoint cannot hold as values (LunarLander's Box2D world): every layer's
    state just before the episode's reset (its generators included), the reset's seed and the actions
    since. ``set_env_state`` puts that state back, resets the same way and replays the actions, which
    gives the very same episode for an env that is deterministic given its generators (Gymnasium's
    contract for ``reset(seed)`` and ``np_random``); ``tests/test_env_state.py`` checks it per env option."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.at_reset: list[dict[str, Any]] = []
        self.reset_seed: int | None = None
        self.actions: list[int] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        if options is not None:
            raise EnvError(
                f"{self.env.spec.id if self.env.spec else self.env}: a reset with options cannot be replayed"
            )
        self.at_reset = [_attributes(layer) for layer in _layers(self.env)]
        self.reset_seed, self.actions = seed, []
        return self.env.reset(seed=seed)

    def step(self, action: Any) -> Any:
        self.actions.append(int(action))
        return self.env.step(action)

    def replay_state(self) -> dict[str, Any]:
        return {
            "at_reset": self.at_reset,
            "seed": self.reset_seed,
            "actions": torch.tensor(self.actions, dtype=torch.int64),
        }

    def replay(self, state: dict[str, Any]) -> None:
        """The saved episode again: the state before its reset, the reset, its actions."""
        layers = _layers(self.env)
        if not state["at_reset"]:  # saved before its first reset (an evaluation env): nothing to replay
            return
        if len(layers) != len(state["at_reset"]):
            raise EnvError(
                f"the checkpoint's env has {len(state['at_reset'])} wrapper layers, this one {len(layers)}"
            )
        for layer, attributes in zip(layers, state["at_reset"], strict=True):
            _restore_attributes(layer, attributes)
        seed = state["seed"]
        self.reset(seed=None if seed is None else int(seed))
        for action in state["actions"].tolist():
            self.step(action)


def _attributes(obj: Any, depth: int = 0) -> dict[str, Any]:
    state = {}
    for name, value in vars(obj).items():
        if name in _NOT_STATE and isinstance(obj, gym.Env):
            continue
        plain = _plain(value, depth)
        if plain is not _SKIP:
            state[name] = plain
    return state


def _unplain(value: Any, current: Any) -> Any:
    if not isinstance(value, dict):
        return value
    if "__ndarray__" in value:
        return value["__ndarray__"].numpy().copy()
    if "__raw_ndarray__" in value:
        dtype = np.dtype(str(value["dtype"]))
        if dtype.hasobject:  # a crafted checkpoint: nothing but plain bytes becomes an array
            raise EnvError(f"the checkpoint's env state holds an array of dtype {dtype}, which no env keeps")
        return (
            np.frombuffer(value["__raw_ndarray__"].numpy().tobytes(), dtype=dtype)
            .reshape(value["shape"])
            .copy()
        )
    if "__int_keys__" in value:
        mapping = current if isinstance(current, dict) else {}
        return {int(k): _unplain(v, mapping.get(k)) for k, v in value["__int_keys__"]}
    if "__generator__" in value:
        if current is None:  # an env never reset here yet (an evaluation env after a resume) has none
            current = np.random.Generator(getattr(np.random, value["__generator__"]["bit_generator"])())
        current.bit_generator.state = value["__generator__"]  # in place: wrappers may share it
        return current
    if "__random_state__" in value:
        name, key, pos, has_gauss, gauss = value["__random_state__"]
        current.set_state((name, key.numpy().astype(np.uint32), pos, has_gauss, gauss))
        return current
    for kind, make in (("__list__", list), ("__tuple__", tuple)):
        if kind in value:
            old = list(current) if isinstance(current, (list, tuple)) else []
            return make(_unplain(v, old[i] if i < len(old) else None) for i, v in enumerate(value[kind]))
    if "__deque__" in value:
        return deque((_unplain(v, None) for v in value["__deque__"]), maxlen=value["maxlen"])
    if "__dict__" in value:
        mapping = current if isinstance(current, dict) else {}
        return {k: _unplain(v, mapping.get(k)) for k, v in value["__dict__"].items()}
    if "__object__" in value:
        _restore_attributes(current, value["__object__"])
        return current
    return value


def _restore_attributes(obj: Any, state: dict[str, Any]) -> None:
    for name, value in state.items():
        setattr(obj, name, _unplain(value, getattr(obj, name, None)))


def _layers(env: gym.Env) -> list[Any]:
    layers = [env.env if isinstance(env, StepsWhileActive) else env]  # the population holds its state
    while isinstance(layers[-1], gym.Wrapper):
        layers.append(layers[-1].env)
    return layers


def env_state(env: gym.Env) -> list[dict[str, Any]]:
    """The state of ``env`` and its wrappers, outermost first; an env with state no checkpoint can keep
    (and no ``StateByReplay`` above it) is refused by name."""
    states: list[dict[str, Any]] = []
    replayed = False
    for layer in _layers(env):
        if isinstance(layer, StateByReplay):
            states.append({"__replay__": layer.replay_state()})
            replayed = True
            continue
        unkept = [] if replayed else _unkept(layer)
        if unkept:
            raise EnvError(
                f"the env's state holds {', '.join(unkept)}, which a checkpoint cannot keep as values: "
                "give it plain values (numbers, strings, numpy arrays or generators, lists and dicts of "
                "them), or create it in the env's constructor, where dqnrepro finds it and keeps each "
                "episode by replaying it (envs.StateByReplay; docs/extending.md)"
            )
        state = _attributes(layer)
        ale = getattr(layer, "ale", None)
        if ale is not None and hasattr(ale, "cloneState"):
            raw = ale.cloneState(include_rng=True).serialize()  # bytes
            state["__ale__"] = torch.frombuffer(bytearray(raw), dtype=torch.uint8)
        states.append(state)
    return states


def set_env_state(env: gym.Env, states: list[dict[str, Any]]) -> None:
    """Put a state from ``env_state`` back into an env built from the same spec."""
    layers = _layers(env)
    if len(layers) != len(states):
        raise EnvError(f"the checkpoint's env has {len(states)} wrapper layers, this one {len(layers)}")
    for layer, state in zip(layers, states, strict=True):
        state = dict(state)
        if "__replay__" in state:
            if not isinstance(layer, StateByReplay):
                raise EnvError("the checkpoint's env state is a replay, this env's is not: a different env")
            layer.replay(state["__replay__"])
            return  # the layers below are the replay's
        raw = state.pop("__ale__", None)
        _restore_attributes(layer, state)
        if raw is not None:
            import ale_py

            layer.ale.restoreState(ale_py.ALEState(bytes(raw.numpy())))


declare_interface("env", EnvSpec)
