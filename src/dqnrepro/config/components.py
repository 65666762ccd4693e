"""The ``_target_`` rules: a config names only registered components (``registry``), a group's keys are
its component's declared settings, of their declared types, and a group is built from the registered
object its ``_target_`` names, never by importing the config's text.

Interface:
- ``COMPONENT_GROUPS``: one config group per component family (``registry.FAMILIES``).
- ``RUNTIME_ARGS``: the facts the loop passes as keyword arguments at build time, never set in YAML.
- ``resolve_target(key, target, family)``: the registered component a ``_target_`` names.
- ``check_targets(node)``: every ``_target_`` of a config, at every depth, names a registered component.
- ``with_objects(node)``: a config with every ``_target_`` replaced by the registered object it names.
- ``check_component_keys(cfg, group)``: each key of a group a declared setting of its component, its value
  of the declared type (pydantic, strictly but for two stated coercions: an int where a float is
  expected, a list where a tuple is).
- ``build(cfg, group, **runtime)``: the group instantiated; a constructor's ValueError (its own range
  checks) becomes a ConfigError naming ``group.key``.
"""

from __future__ import annotations

import difflib
import functools
import types
import typing
from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from pydantic import ConfigDict, TypeAdapter, ValidationError

from dqnrepro import registry
from dqnrepro.errors import ConfigError

COMPONENT_GROUPS = registry.FAMILIES  # one config group per component family


def resolve_target(key: str, target: Any, family: str | None = None) -> Any:
    """The registered component ``target`` (the value of ``key``) names, of ``family`` (a group's own
    ``_target_``) or of any family (one nested in a component's settings): ``registry.lookup``. Nothing
    a config names is imported by its text; an unregistered name is refused with the registered ones."""
    return registry.lookup(target, family, key)


def check_targets(node: Any, key: str = "") -> None:
    """Every ``_target_`` of a config, at every depth (a component's keyword arguments are instantiated
    too), names a registered component: a group's own of that group's family (``resolve_target``)."""
    with_objects(node, key)


def with_objects(node: Any, key: str = "") -> Any:
    """``node`` with every ``_target_`` replaced by the registered object it names (checked as
    ``check_targets`` says), so that building never imports anything by a config's text."""
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            path = f"{key}.{k}" if key else str(k)
            if k == "_target_":
                group = key if key in registry.FAMILIES else None  # a group's own target: its family's
                out[k] = resolve_target(path, v, group)
            else:
                out[k] = with_objects(v, path)
        return out
    if isinstance(node, list):
        return [with_objects(v, f"{key}[{i}]") for i, v in enumerate(node)]
    return node


def check_component_keys(cfg: DictConfig, group: str) -> None:
    """Every key of ``cfg[group]`` is a declared setting of its component (``registry.declared_settings``:
    its constructor's keywords, ``**kwargs`` followed up its base classes) and of the declared type; the
    loop's runtime facts (``RUNTIME_ARGS``) are not set in YAML."""
    node = cfg[group]
    target = node.get("_target_")
    if target is None:
        raise ConfigError(f"{group} has no _target_; choose one of the options in conf/{group}/")
    fn = resolve_target(f"{group}._target_", target, group)
    declared, closed = registry.declared_settings(fn)
    settings = [str(k) for k in node if not str(k).startswith("_")]
    own = sorted(k for k in declared if k not in RUNTIME_ARGS and k != "params")
    allowed = ", ".join(own) or "none (its settings come from agent.* and the other groups)"
    for key in settings:
        if closed and key not in declared:
            close = difflib.get_close_matches(key, own, n=1)
            guess = f"did you mean {group}.{close[0]}? " if close else ""
            raise ConfigError(f"{group}.{key} is not a setting of {target}; {guess}allowed: {allowed}")
        if key in RUNTIME_ARGS:
            raise ConfigError(
                f"{group}.{key} is set by the loop at build time (from agent.* or the other groups), "
                f"not in {group}; allowed here: {allowed}"
            )
    values = OmegaConf.to_container(node, resolve=True)
    assert isinstance(values, dict)
    for key in settings:
        hint = declared[key].hint if key in declared else None
        if hint is not None and not _conforms(hint, values[key]):
            raise ConfigError(
                f"{group}.{key} ({values[key]!r}) must be {_describe(hint)} "
                f"(the type of {target}'s {key}, declared by {declared[key].declared_by})"
            )


@functools.cache
def _adapter(hint: Any) -> TypeAdapter:
    return TypeAdapter(hint, config=ConfigDict(arbitrary_types_allowed=True))


def _conforms(hint: Any, value: Any) -> bool:
    """Strict pydantic validation, with the two stated coercions: pydantic's strict mode already takes
    an int for a float; a YAML list stands for a tuple."""
    try:
        adapter = _adapter(hint)
    except Exception:  # an annotation pydantic cannot express: the constructor checks it
        return True
    candidates = [value, tuple(value)] if isinstance(value, list) else [value]
    for candidate in candidates:
        try:
            adapter.validate_python(candidate, strict=True)
            return True
        except ValidationError:
            continue
    return False


def _describe(hint: Any) -> str:
    """``float | None`` -> 'float or null'; ``Sequence[int]`` -> 'a list of int'."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if hint is type(None):
        return "null"
    if origin is typing.Literal:
        return f"one of {list(args)}"
    if origin is not None and args:
        inner = ", ".join(_describe(a) for a in args if a is not Ellipsis)
        return f"a list of {inner}" if origin is not dict else f"a mapping of {inner}"
    return getattr(hint, "__name__", str(hint))


# Facts known only at run time, passed by the loop as keyword arguments (never set in YAML).
RUNTIME_ARGS = (
    "obs_shape",
    "n_actions",
    "num_agents",
    "init_generators",
    "obs_dtype",
    "device",
    "sample_generators",
    "gamma",
    "frame_stack",
    "envs_per_agent",  # env.num_envs, for the replay's stretch per env
    # the learner's: built networks and optimiser factories, and the shared agent.* settings
    "network",
    "make_optimizer",
    "make_lr_schedule",
    "total_updates",  # an lr schedule over the budget: the gradient updates an agent's budget holds
    "loss",
    "double_dqn",
    "bootstrap_on_truncation",
    "grad_clip_value",
    "grad_clip_norm",
    "agent_streams",  # the learner's per-agent random streams by name (a noisy network's, its own)
    "precision",  # the top-level key: the learner's products in float32 or bfloat16
    "fast_paths",  # the top-level key: the hand-written backward where the network and loss offer it
    "tau_embedding_dim",  # IQN's embedding of those fractions, the learner's choice
    "atoms",  # a network's outputs per action, the learner's choice (learner.num_atoms, ...)
)


def build(cfg: DictConfig, group: str, **runtime: Any) -> Any:
    """Instantiate ``cfg[group]``; a constructor's ValueError becomes a ConfigError naming ``group.key``."""
    node = OmegaConf.to_container(cfg[group], resolve=True)
    try:  # every _target_ as its registered object: nothing is imported by the config's text
        built = instantiate(with_objects(node, group), _convert_="all", **runtime)
    except InstantiationException as err:
        cause = err.__cause__
        if isinstance(cause, ConfigError):
            raise cause from None
        if isinstance(cause, (ValueError, TypeError)):
            raise ConfigError(f"{group}.{cause}") from None
        raise
    assert isinstance(node, dict)
    return registry.check_interface(group, built, f"{group}._target_ ({node.get('_target_')})")
