"""A run's settings identity: 16 hex digits naming what its agents learn, the ledger's key for a row.

Interface:
- ``variant_hash(resolved)``: the hash of a resolved config's settings identity (the runs' ``variant_hash``
  tag; ``make zoo`` and ``plan=true`` find a preset's rows in the results ledger by it).
- ``identity_settings(resolved)``: the normalised settings that are hashed.
- ``settings_of(overrides)``: the resolved config that a job given these overrides trains (for tools that
  hash a preset without training it: the zoo, the hash pins).

Normalisation before hashing, so that a change which changes no agent's numbers leaves every hash, and
so every ledger row, where it was:
1. Keys that decide no agent's numbers are left out (``config.variant.NON_VARIANT_KEYS``: seeds, bookkeeping).
2. Every component's ``_target_`` is its registered name (``registry.registered_name``), however it is
   spelled: a component that moves keeps its name, two spellings of one component are one setting.
3. A key dqnrepro did not have when the hash was frozen (the keys listed in ``identity_keys_v1.txt``)
   counts only where it differs from its declared default: the field's default for a plain section's
   key, the constructor's default for a component's setting, the default option's component for a new
   group's ``_target_``. A new key at its default is as if it were absent; set to anything else, it makes
   a new hash. Changing a declared default is a change of numerics (``NUMERICS_REVISION``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import json
from pathlib import Path
from typing import Any

from dqnrepro.config.choices import default_config
from dqnrepro.config.components import COMPONENT_GROUPS, resolve_target
from dqnrepro.config.schema import TopLevel
from dqnrepro.config.variant import NON_VARIANT_KEYS, is_under
from dqnrepro.config_files import CONF_DIR
from dqnrepro.registry import registered_name

V1_KEYS_FILE = Path(__file__).resolve().parent / "identity_keys_v1.txt"
_NO_DEFAULT = object()  # a key whose default nobody declared: it always counts


def variant_hash(resolved: dict) -> str:
    """What the agents learn, as 16 hex digits: two runs with the same hash trained the same settings,
    however their overrides spelled them; a preset whose settings change gets a new one."""
    text = json.dumps(identity_settings(resolved), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def identity_settings(resolved: dict) -> dict:
    """The resolved config as the hash sees it (the three steps of this module's docstring)."""
    out: dict = {}
    for key, value in resolved.items():
        if is_under(str(key), NON_VARIANT_KEYS) or key == "hydra":
            continue
        if key in COMPONENT_GROUPS and isinstance(value, dict):
            node = _component(str(key), value)
            if node or not value or key in v1_keys():
                out[key] = node
        else:
            kept = _plain(str(key), value)
            if kept is not _DROPPED:
                out[key] = kept
    return out


_DROPPED = object()


def _plain(path: str, value: Any) -> Any:
    """A plain section's value with its new keys at their defaults dropped (``_DROPPED``: all of it)."""
    if is_under(path, NON_VARIANT_KEYS):
        return _DROPPED
    if isinstance(value, dict):
        kept = {
            k: v for k, v in ((k, _plain(f"{path}.{k}", v)) for k, v in value.items()) if v is not _DROPPED
        }
        return kept if kept or not value or path in v1_keys() else _DROPPED
    if path not in v1_keys() and value == _plain_default(path):
        return _DROPPED
    return value


def _component(group: str, node: dict) -> dict:
    """A component group's settings: its target by registered name, its new settings at their defaults
    dropped."""
    out = {}
    target = node.get("_target_")
    for key, value in node.items():
        path = f"{group}.{key}"
        if key == "_target_":
            value = component_name(path, value)
        if path not in v1_keys() and value == _component_default(group, str(key), target):
            continue
        out[key] = value
    return out


def component_name(key: str, target: Any) -> str:
    """A ``_target_``'s registered name (an alias, a name the component once had, gives its name now)."""
    return registered_name(resolve_target(key, target))


@functools.cache
def _default_targets() -> dict[str, str]:
    """Each group's default component (its option in conf/train.yaml's defaults list), by registered name."""
    chosen = default_config()
    return {
        g: component_name(f"{g}._target_", chosen[g]["_target_"])
        for g in COMPONENT_GROUPS
        if isinstance(chosen.get(g), dict) and "_target_" in chosen[g]
    }


def _plain_default(path: str) -> Any:
    """The dataclass default of a plain key (``budget.stop_score``), or ``_NO_DEFAULT``."""
    schema: Any = TopLevel
    parts = path.split(".")
    for depth, part in enumerate(parts):
        found = {f.name: f for f in dataclasses.fields(schema)}.get(part)
        if found is None:
            return _NO_DEFAULT
        if depth == len(parts) - 1:
            return found.default if found.default is not dataclasses.MISSING else _NO_DEFAULT
        schema = found.default_factory
        if not dataclasses.is_dataclass(schema):
            return _NO_DEFAULT
    return _NO_DEFAULT


def _component_default(group: str, key: str, target: Any) -> Any:
    """A component setting's declared default: for ``_target_``, the default option's component (the
    group's choice in conf/train.yaml); else the default of the constructor's parameter ``key``."""
    if key == "_target_":
        return _default_targets().get(group, _NO_DEFAULT)
    try:
        parameter = inspect.signature(resolve_target(f"{group}._target_", target)).parameters.get(key)
    except (TypeError, ValueError):
        return _NO_DEFAULT
    if parameter is None or parameter.default is inspect.Parameter.empty:
        return _NO_DEFAULT
    default = parameter.default
    return list(default) if isinstance(default, tuple) else default  # as the YAML spells a tuple


@functools.cache
def v1_keys() -> frozenset[str]:
    """The keys of settings hash v1: every one of them counts, at any value (the frozen list's file)."""
    lines = V1_KEYS_FILE.read_text().splitlines()
    return frozenset(line.strip() for line in lines if line.strip() and not line.startswith("#"))


def settings_of(overrides: list[str], conf_dir: Path = CONF_DIR) -> dict:
    """The resolved config a job with these overrides trains: composed, its command-line choices and
    ``smoke`` applied as ``prepare_job`` applies them, without Hydra's section."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from dqnrepro.config.choices import apply_command_line_choices
    from dqnrepro.config.smoke import apply_smoke

    with initialize_config_dir(str(conf_dir), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    cfg = apply_smoke(apply_command_line_choices(cfg, overrides, conf_dir))
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    return resolved
