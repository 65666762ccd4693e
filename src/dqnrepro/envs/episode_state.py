"""An env's state for checkpoints: what a resumed run needs to continue the very same episodes.

Interface: ``env_state(env)`` (the state of an env and its wrappers, outermost first) and
``set_env_state(env, states)`` (put it back into an env built from the same spec); ``unkept_state(env)``
(what of an env's state a checkpoint cannot keep as values); ``StateByReplay`` (an env with such state,
kept by replaying its episode). The state is captured as tensors, numbers, strings and lists/dicts of
them (``_plain``; back with ``_unplain``), so a checkpoint still loads with
``torch.load(weights_only=True)``: the plain attributes of every wrapper and of the env (arrays, numpy
generators, counters), MinAtar's game objects, and ALE's emulator state (with its RNG).
"""

from __future__ import annotations

import inspect
from collections import deque
from typing import Any, cast

import gymnasium as gym
import numpy as np
import torch

from dqnrepro.envs.env_error import EnvError
from dqnrepro.envs.wrappers import StepsWhileActive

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
