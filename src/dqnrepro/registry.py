"""Registered component names: the one name a component is known by in configs, checkpoints, policies and
settings hashes, wherever its code lives.

Interface:
- ``register(name)``: a decorator; the class or function it decorates is known as ``name`` from then on.
- ``registered_name(obj)``: ``obj``'s registered name; for a component never registered, the dotted path
  of its definition (``module.qualname``), which is what today's configs spell.

A component that moves to another module registers its old path, so that every settings hash that named
it (``identity.variant_hash``) stays as it was.
"""

from __future__ import annotations

from typing import Any, TypeVar

T = TypeVar("T")

_NAMES: dict[int, tuple[Any, str]] = {}  # id(obj) -> (obj, name): the object is held, so its id stays its own


def register(name: str):
    """``@register("dqnrepro.networks.MLP")``: the decorated object's registered name is ``name``."""

    def decorate(obj: T) -> T:
        _NAMES[id(obj)] = (obj, name)
        return obj

    return decorate


def registered_name(obj: Any) -> str:
    held = _NAMES.get(id(obj))
    if held is not None and held[0] is obj:
        return held[1]
    return f"{obj.__module__}.{obj.__qualname__}"
