"""Plugins: installed packages that add components and config options, found because they are installed.

A plugin declares, in its own pyproject.toml, an entry point of the group ``dqnrepro.components`` naming a
module: importing that module registers its components (``registry.register``). A ``conf/`` folder
beside that module joins the config search path (``hydra_plugins/dqnrepro_plugins``), so its options
(``conf/learner/<name>.yaml``, ``conf/env/<name>.yaml``, ...) are chosen like the project's own.

Interface:
- ``entry_points()``: the installed plugins' entry points, in a stable order.
- ``load_plugins(origin)``: import every plugin's module (the registry calls it once); a plugin that
  fails to import is refused, naming its entry point and distribution.
- ``conf_dirs()``: each plugin's conf folder, found from its module's spec without importing plugin code
  (``--help`` lists plugin options in well under a second); an option name that two plugins, or a plugin
  and the project, both claim is refused, naming both.
- ``provenance()``: each plugin's distribution, version and (for a checkout) commit, for runs, policy
  files and ledger rows.

Nothing here reads a path or a module name from a config, the command line or the environment: a
plugin is an installed distribution or it is nothing.
"""

from __future__ import annotations

import functools
import importlib
import importlib.machinery
import importlib.metadata
import importlib.util
import subprocess
from dataclasses import dataclass
from pathlib import Path

from dqnrepro.errors import ConfigError

GROUP = "dqnrepro.components"


@dataclass(frozen=True)
class PluginConf:
    entry_point: str  # the entry point's name
    module: str
    distribution: str
    version: str
    path: Path  # its conf/ folder


def entry_points() -> list[importlib.metadata.EntryPoint]:
    return sorted(importlib.metadata.entry_points(group=GROUP), key=lambda ep: (ep.name, ep.value))


def _distribution(ep: importlib.metadata.EntryPoint) -> tuple[str, str]:
    dist = ep.dist
    return (dist.metadata["Name"], dist.version) if dist is not None else ("an unknown distribution", "?")


def _who(ep: importlib.metadata.EntryPoint) -> str:
    name, version = _distribution(ep)
    return f"the plugin {ep.name!r} ({ep.value}, from {name} {version})"


def load_plugins(origin: list[str]) -> None:
    """Import each plugin's module, its registrations credited to its distribution (``origin``'s top)."""
    for ep in entry_points():
        name, version = _distribution(ep)
        origin.append(f"{name} {version}")
        try:
            importlib.import_module(ep.module)
        except ConfigError as err:  # a name it registers is taken
            raise ConfigError(f"{_who(ep)}: {err}") from None
        except Exception as err:
            raise ConfigError(
                f"{_who(ep)} failed to import ({type(err).__name__}: {err}); fix it or uninstall {name} "
                f"(pip uninstall {name})"
            ) from None
        finally:
            origin.pop()


def _module_file(module: str) -> Path | None:
    """Where ``module`` would be imported from, found without executing it or its packages."""
    parts = module.split(".")
    spec = importlib.machinery.PathFinder.find_spec(parts[0])
    for depth in range(1, len(parts)):
        if spec is None or not spec.submodule_search_locations:
            return None
        spec = importlib.machinery.PathFinder.find_spec(
            ".".join(parts[: depth + 1]), list(spec.submodule_search_locations)
        )
    if spec is None or not spec.origin or spec.origin in ("built-in", "frozen"):
        return None
    return Path(spec.origin)


@functools.cache
def found_conf_dirs() -> tuple[PluginConf, ...]:
    """Every plugin's conf/ folder (beside its entry point's module), as found (``conf_dirs`` checks them)."""
    found = []
    for ep in entry_points():
        where = _module_file(ep.module)
        if where is not None and (where.parent / "conf").is_dir():
            name, version = _distribution(ep)
            found.append(PluginConf(ep.name, ep.module, name, version, where.parent / "conf"))
    return tuple(found)


def conf_dirs() -> tuple[PluginConf, ...]:
    """Every plugin's conf/ folder, refused where an option name is claimed twice (by two plugins, or by a
    plugin and the project)."""
    from dqnrepro.config_files import CONF_DIR

    found = found_conf_dirs()
    claimed = {option: "dqnrepro" for option in _options(CONF_DIR)}
    for plugin in found:
        for option in _options(plugin.path):
            if option in claimed:
                raise ConfigError(
                    f"the option {option} is claimed twice: by {claimed[option]} and by the plugin "
                    f"{plugin.entry_point!r} ({plugin.distribution} {plugin.version}, {plugin.path}); an "
                    "option name names one file: rename one of them"
                )
            claimed[option] = f"the plugin {plugin.entry_point!r} ({plugin.distribution} {plugin.version})"
    return tuple(found)


def _options(conf: Path) -> list[str]:
    """``group=option`` for every option file of a conf folder (its top-level files are not options)."""
    return sorted(f"{p.parent.relative_to(conf)}={p.stem}" for p in conf.glob("*/**/*.yaml"))


@functools.cache
def provenance() -> dict[str, dict[str, str]]:
    """Each installed plugin's distribution -> its version, and its git commit where it is a checkout."""
    out: dict[str, dict[str, str]] = {}
    for ep in entry_points():
        name, version = _distribution(ep)
        entry = {"version": version, "entry_point": ep.name}
        where = _module_file(ep.module)
        if where is not None:
            commit = _git_commit(where.parent)
            if commit:
                entry["commit"] = commit
        out[name] = entry
    return out


def _git_commit(folder: Path) -> str | None:
    try:
        done = subprocess.run(
            ["git", "-C", str(folder), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None
