"""The component registry: the only things a config's ``_target_`` can name, each with its family.

Interface:
- ``register(family, name=None, aliases=())``: a decorator; the class or function it decorates becomes
  the component ``name`` (by default the dotted path of its definition) of ``family``. The project
  registers its own where they are defined; an installed plugin registers its own when the module named
  by its ``dqnrepro.components`` entry point is imported (``plugins.py``).
- ``lookup(name, family=None, key="_target_")``: the registered object of that name (or alias) and
  family, else a ``ConfigError`` naming ``key``; nothing a config names is ever imported by its text.
- ``registered_name(obj)``: the name ``obj`` is registered under (for a component that moved, the name
  it had, so that checkpoints, policy files and settings hashes keep working).
- ``components(family=None)``: the registered names, by family.
- ``declared_settings(obj)``: a component's settings (name, type, default, who declares it) read from
  its constructor's signature, following ``**kwargs`` up the base classes (the learner pattern's
  ``**shared``), and whether that list is closed (every key it takes is on it).

Threat model (docs/robustness.md): installed distributions and the user's environment are trusted, so
the project's modules and the modules of installed plugins' entry points are imported; config values
from any source, checkpoints, policy files, stores and ledgers are not, so none of them can name
anything that was not registered.
"""

from __future__ import annotations

import importlib
import inspect
import typing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from dqnrepro.errors import ConfigError

T = TypeVar("T")

# The component families, one per config group (config.COMPONENT_GROUPS is this tuple), in the order
# the groups are checked and built.
FAMILIES = (
    "network",
    "replay",
    "exploration",
    "target_update",
    "reward_clip",
    "loss",
    "optimizer",
    "lr_schedule",
    "learner",
    "env",
)
# The project's modules whose import registers its components (their definitions carry @register).
PROJECT_MODULES = (
    "dqnrepro.networks",
    "dqnrepro.replay",
    "dqnrepro.rollout",
    "dqnrepro.exploration",
    "dqnrepro.target_update",
    "dqnrepro.reward_clip",
    "dqnrepro.losses",
    "dqnrepro.learners",
    "dqnrepro.learners.dqn",
    "dqnrepro.learners.c51",
    "dqnrepro.learners.qr",
    "dqnrepro.learners.iqn",
    "dqnrepro.learners.pqn",
    "dqnrepro.envs",
    "dqnrepro.fast.optimizers",
)
# Library classes the project's presets build, registered by their public names.
LIBRARY_COMPONENTS = {
    "torch.optim.Adam": "optimizer",
    "torch.optim.AdamW": "optimizer",
    "torch.optim.RMSprop": "optimizer",
    "torch.optim.SGD": "optimizer",
    "torch.optim.lr_scheduler.LinearLR": "lr_schedule",
}
PROJECT = "dqnrepro"


@dataclass(frozen=True)
class Component:
    name: str
    family: str
    obj: Any
    origin: str  # "dqnrepro", "library" or the plugin's distribution and version


_BY_NAME: dict[str, Component] = {}  # registered names and aliases
_NAMES: dict[int, tuple[Any, str]] = {}  # id(obj) -> (obj, its registered name): the object is held
_origin = [PROJECT]  # who is registering now (plugins.py sets a plugin's distribution while it loads)
_loaded = False


def register(family: str, name: str | None = None, aliases: Sequence[str] = ()) -> Callable[[T], T]:
    """``@register("network")``: the decorated class or function is the component ``name`` (default: the
    dotted path of its definition) of ``family``, also found by its ``aliases`` (names it once had)."""
    if family not in FAMILIES:
        raise ValueError(f"family {family!r} is not one of {', '.join(FAMILIES)}")

    def decorate(obj: T) -> T:
        own = name or f"{obj.__module__}.{obj.__qualname__}"  # type: ignore[attr-defined]
        for each in (own, *aliases):
            _add(Component(own, family, obj, _origin[-1]), each)
        _NAMES[id(obj)] = (obj, own)
        return obj

    return decorate


_INTERFACES: dict[str, tuple[Any, ...]] = {}  # family -> what its built components must be


def declare_interface(family: str, *kinds: Any) -> None:
    """What every built component of ``family`` must be an instance of (a class, or a runtime-checkable
    Protocol: its methods and attributes present); the family's own module declares it."""
    _INTERFACES[family] = kinds


def check_interface(family: str, built: Any, key: str) -> Any:
    """``built`` (what ``key``'s component made) if it keeps its family's interface; else refused, naming
    the component and what the family needs, when it is built: never a crash inside the loop."""
    load()
    kinds = _INTERFACES.get(family, ())
    if kinds and not isinstance(built, kinds):
        needs = " or ".join(k.__qualname__ for k in kinds)
        missing = sorted(m for k in kinds for m in _protocol_members(k) if not hasattr(built, m))
        lacks = f" (it lacks {', '.join(missing)})" if missing else ""
        raise ConfigError(
            f"{key} built a {type(built).__qualname__}, which does not keep the {family} family's interface: "
            f"it must be: {needs}{lacks} (docs/extending.md)"
        )
    return built


def _protocol_members(kind: Any) -> set[str]:
    """A Protocol's attributes and methods (nothing for a plain class)."""
    if not getattr(kind, "_is_protocol", False):
        return set()
    methods = {n for n, v in vars(kind).items() if callable(v) and not n.startswith("_")}
    return methods | set(getattr(kind, "__annotations__", {}))


def _add(component: Component, spelled: str) -> None:
    held = _BY_NAME.get(spelled)
    if held is not None and held.obj is not component.obj:
        raise ConfigError(
            f"the component name {spelled!r} is registered twice: by {held.origin} ({held.family}) and by "
            f"{component.origin} ({component.family}); a name names one component: rename one of them"
        )
    _BY_NAME[spelled] = component


def registered_name(obj: Any) -> str:
    """``obj``'s registered name; an object never registered by the dotted path of its definition."""
    held = _NAMES.get(id(obj))
    if held is not None and held[0] is obj:
        return held[1]
    return f"{obj.__module__}.{obj.__qualname__}"


def load() -> None:
    """Register everything once: the project's components, the library ones, the installed plugins'."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    for module in PROJECT_MODULES:
        importlib.import_module(module)
    for public, family in LIBRARY_COMPONENTS.items():
        module, _, attr = public.rpartition(".")
        obj = getattr(importlib.import_module(module), attr)
        _origin.append("library")
        try:
            register(family, public)(obj)
        finally:
            _origin.pop()
    from dqnrepro.plugins import load_plugins  # the installed plugins register on import

    load_plugins(_origin)


def lookup(name: Any, family: str | None = None, key: str = "_target_") -> Any:
    """The registered component ``name`` of ``family`` (of any family where ``family`` is None)."""
    load()
    component = _BY_NAME.get(name) if isinstance(name, str) else None
    if component is not None and family in (None, component.family):
        return component.obj
    text = str(name)
    shown = f"{text[:120]!r}{'...' if len(text) > 120 else ''}"
    if component is not None:
        raise ConfigError(
            f"{key} ({shown}) is a {component.family} component, not a {family} one; registered {family} "
            f"components: {', '.join(components(family))}"
        )
    what = f"{family} component" if family else "component"
    choices = components(family)
    top = text.split(".", 1)[0]
    missing = (
        f"; if it is a plugin's, install the package that provides the module {top!r} and run again"
        if "." in text and top.isidentifier() and top not in (PROJECT, "torch")
        else ""
    )
    raise ConfigError(
        f"{key} ({shown}) is not a registered {what}: a _target_ names one of {', '.join(choices)}, or a "
        f"component of an installed plugin (docs/extending.md){missing}"
    )


def plugins_used(config: Any) -> dict[str, dict[str, str]]:
    """The installed plugins whose components ``config`` (a resolved config, or any part of one) names,
    by distribution: version, entry point and, for a checkout, commit (``plugins.provenance``); what a
    run, a policy file and a ledger row record, so that a result says which code made it."""
    from dqnrepro.plugins import provenance

    load()
    found = provenance()
    used = {}
    for name in _targets(config):
        held = _BY_NAME.get(name)
        if held is not None and held.origin not in (PROJECT, "library"):
            distribution = held.origin.rsplit(" ", 1)[0]
            used[distribution] = found.get(distribution, {"version": held.origin.rsplit(" ", 1)[-1]})
    return dict(sorted(used.items()))


def _targets(node: Any) -> Iterator[str]:
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "_target_" and isinstance(v, str):
                yield v
            yield from _targets(v)
    elif isinstance(node, list):
        for v in node:
            yield from _targets(v)


def check_plugins_installed(recorded: Any, what: str) -> None:
    """``what`` (a policy file, say) was made with the plugins ``recorded`` (``plugins_used``): each must be
    installed now, or it is refused naming the distribution to install (and its version and commit)."""
    if recorded in (None, {}):
        return
    if not isinstance(recorded, dict):
        raise ConfigError(f"{what}: its plugins ({str(recorded)[:120]!r}) are not a mapping of distributions")
    from importlib.metadata import PackageNotFoundError, version

    for distribution, made_with in recorded.items():
        try:
            version(str(distribution))
        except (PackageNotFoundError, ValueError):
            wanted = made_with if isinstance(made_with, dict) else {}
            detail = ", ".join(f"{k} {str(v)[:40]}" for k, v in wanted.items() if k in ("version", "commit"))
            name = str(distribution)[:100]
            raise ConfigError(
                f"{what} was made with the plugin {name!r} ({detail or 'no version recorded'}), which is "
                f"not installed: install it (pip install {name}, or pip install -e <its checkout>) and "
                "run again"
            ) from None


def components(family: str | None = None) -> list[str]:
    """The registered names (aliases left out) of ``family``, or of every family."""
    load()
    return sorted({c.name for c in _BY_NAME.values() if family in (None, c.family)})


def component(name: str) -> Component:
    """The registration of ``name`` (a registered name or alias), for who registered it."""
    load()
    return _BY_NAME[name]


@dataclass(frozen=True)
class Setting:
    """One keyword a component takes: its resolved annotation (None where it has none or it cannot be
    resolved: the constructor checks it), its default (``inspect.Parameter.empty`` if required) and the
    class or function whose signature declares it."""

    name: str
    hint: Any
    default: Any
    declared_by: str


def declared_settings(obj: Any) -> tuple[dict[str, Setting], bool]:
    """``obj``'s settings by name, and whether they are all it takes.

    A class's settings are its ``__init__``'s keywords; where that takes ``**kwargs`` they are passed to
    the base class (``super().__init__(**shared)``, the learner pattern), so the walk goes on up the
    method resolution order to the first ``__init__`` without ``**kwargs``: the list is then closed. A
    function with ``**kwargs`` is open (its keys cannot be known). A subclass's declaration of a name
    wins over its base's."""
    if inspect.isclass(obj):
        inits = [c.__dict__["__init__"] for c in obj.__mro__ if "__init__" in c.__dict__ and c is not object]
    else:
        inits = [obj]
    found: dict[str, Setting] = {}
    for fn in inits:
        try:
            params = inspect.signature(fn).parameters.values()
        except (TypeError, ValueError):  # a builtin without a signature: its keys cannot be known
            return found, False
        hints = _hints(fn)
        opens = False
        for p in params:
            if p.kind is inspect.Parameter.VAR_KEYWORD:
                opens = True
            elif p.kind is not inspect.Parameter.VAR_POSITIONAL and p.name != "self" and p.name not in found:
                found[p.name] = Setting(p.name, hints.get(p.name), p.default, fn.__qualname__)
        if not opens:
            return found, True
    return found, inspect.isclass(obj)  # a class's walk ends at object, which takes no keyword


def _hints(fn: Any) -> dict[str, Any]:
    """``fn``'s resolved parameter annotations; none where they cannot be resolved."""
    try:
        return typing.get_type_hints(fn)
    except Exception:
        return {}
