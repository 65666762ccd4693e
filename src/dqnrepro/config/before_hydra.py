"""What must hold before Hydra writes anything (its run folder, ``.hydra/`` and its log), checked on the
config as Hydra composed it from the command line.

Interface:
- ``check_before_hydra(config, run_dir)``: every value resolves, only the config's own resolvers, names
  that are names, the stores the job would write, each group's keys, and for a single run the whole job's
  validation and a run folder that is neither planted with links nor another job's.
- ``check_resolvers(config)``: only ``CONFIG_RESOLVERS`` (the config itself, the clock): every value is
  logged, so nothing is read from outside the config.
- ``check_stores(config)``: the MLflow and Optuna stores parsed, an SQLite file empty, new or the owner's.
- ``JOB_FILES``: the files that make a folder another job's.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from dqnrepro import plugins, registry
from dqnrepro.config.choices import apply_command_line_choices
from dqnrepro.config.components import COMPONENT_GROUPS, check_component_keys
from dqnrepro.config.smoke import apply_smoke
from dqnrepro.config.validation import check_name, validate
from dqnrepro.errors import ConfigError
from dqnrepro.uris import MLFLOW_TABLES, check_sqlite_owner, parse_store, without_credentials

JOB_FILES = ("config.yaml", "overrides.yaml", "checkpoint.pt", "checkpoint.json", "unsent.json")


OPTUNA_TABLES = {"studies", "trials", "version_info"}  # what every Optuna RDB storage holds


# Resolvers that read only the config itself (or the clock): every value of a job is logged, so one read
# from outside it (oc.env: the environment) would log what was never meant to be; a shell variable on the
# command line ($SECRET, expanded by the shell) is the explicit way to pass one.
CONFIG_RESOLVERS = {"oc.select", "oc.dict.keys", "oc.dict.values", "oc.create", "oc.deprecated", "now"}
RESOLVER = re.compile(r"\$\{\s*([A-Za-z_][\w.]*)\s*:")


def check_resolvers(config: DictConfig) -> None:
    """Every value outside ``hydra`` uses only ``CONFIG_RESOLVERS``; another (``oc.env``, ``oc.decode``,
    a custom one) is refused naming the key, before anything resolves it."""

    def walk(node: Any, where: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{where}.{k}" if where else str(k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{where}[{i}]")
        elif isinstance(node, str):
            for name in RESOLVER.findall(node):
                if name not in CONFIG_RESOLVERS:
                    raise ConfigError(
                        f"{where} ({node[:80]!r}) reads ${{{name}:...}}, from outside the config; every "
                        "value is logged, so give the value itself (a shell variable on the command "
                        "line, e.g. study=$MY_STUDY, is the explicit way)"
                    )

    raw = OmegaConf.to_container(config, resolve=False)
    assert isinstance(raw, dict)
    walk({k: v for k, v in raw.items() if k != "hydra"}, "")
    uri = config.get("tracking_uri")
    if isinstance(uri, str) and without_credentials(uri) != uri:
        raise ConfigError(
            "tracking_uri holds a user and password in a config file, which Hydra would save with the "
            "job: set MLFLOW_TRACKING_USERNAME and MLFLOW_TRACKING_PASSWORD instead (docs/tracking.md)"
        )


def check_stores(config: DictConfig) -> None:
    """Every store the job would write, parsed once (``uris.parse_store``) and, for an SQLite file, its
    real file checked to be empty, new or the owner's: the MLflow store (``MLFLOW_TRACKING_URI``, else
    ``tracking_uri``) and an Optuna sweeper's ``storage``."""
    for key, text in (
        ("MLFLOW_TRACKING_URI", os.environ.get("MLFLOW_TRACKING_URI")),
        ("tracking_uri", None if os.environ.get("MLFLOW_TRACKING_URI") else config.get("tracking_uri")),
    ):
        if text:
            store = parse_store(str(text), key)
            if store.sqlite_file is not None:
                _owned(store.sqlite_file, MLFLOW_TABLES, key, "MLflow")
    storage = OmegaConf.select(config, "hydra.sweeper.storage", default=None)
    if storage:
        store = parse_store(str(storage), "hydra.sweeper.storage")
        if store.sqlite_file is not None:
            _owned(store.sqlite_file, OPTUNA_TABLES, "hydra.sweeper.storage", "Optuna")


def _owned(path: Path, tables: set[str], key: str, owner: str) -> None:
    try:
        check_sqlite_owner(path, tables, key, owner)
    except OSError as err:
        if "locked" in str(err):  # another job writes it now: it is a store in use, the store's wait is ahead
            return
        raise ConfigError(f"{key}: {err}; it is left as it is: give a new file or an {owner} store") from None


def check_before_hydra(config: DictConfig, run_dir: bool = True) -> None:
    """What must hold before Hydra writes anything (its run folder, ``.hydra/`` and its log): every value
    resolves (an unknown interpolation is named, not a traceback), the experiment and study are names,
    and, for a single run, ``hydra.run.dir`` is neither planted with links where Hydra writes nor another
    job's folder (unless this job resumes, which may reuse a fixed run folder)."""
    check_resolvers(config)
    for key in config:
        if key == "hydra":
            continue
        try:  # each section in place: its interpolations may name any other section (${budget.env_steps})
            node = config[key]
            if isinstance(node, DictConfig | ListConfig):
                OmegaConf.to_container(node, resolve=True)
        except OmegaConfBaseException as err:
            where = str(getattr(err, "full_key", "") or key)
            first = str(getattr(err, "msg", err)).splitlines()[0]
            raise ConfigError(f"{where}: {first}; fix or remove the interpolation") from None
    for key, what in (("experiment_name", "an MLflow experiment name"), ("study", "a study name")):
        value = config.get(key)
        if value is not None:
            check_name(key, str(value), what)
    check_stores(config)
    plugins.conf_dirs()  # an option name two installed plugins (or a plugin and dqnrepro) claim
    registry.load()  # the components, a plugin's too: one that fails to import is refused here
    task = OmegaConf.select(config, "hydra.overrides.task")  # each group as the job will build it
    chosen = apply_command_line_choices(config, [str(o) for o in task]) if task else config
    for group in COMPONENT_GROUPS:  # each group's keys declared settings of its component, of their types
        if group in chosen:
            check_component_keys(chosen, group)
    if run_dir and all(group in chosen for group in COMPONENT_GROUPS):
        job = OmegaConf.masked_copy(chosen, [str(k) for k in chosen if k != "hydra"])
        validate(apply_smoke(job))  # a single run's whole config: refused before Hydra makes its folder
    if OmegaConf.select(config, "hydra.job.chdir") is True:
        raise ConfigError(
            "hydra.job.chdir (true): a job would run inside its output folder and put a store of its own "
            "there (dqnrepro makes every path absolute and keeps your folder); leave hydra.job.chdir=false"
        )
    if not run_dir:
        return
    folder = Path(str(OmegaConf.select(config, "hydra.run.dir")))
    hydra_files = [
        folder / ".hydra",
        *(folder / ".hydra" / f"{n}.yaml" for n in ("config", "hydra", "overrides")),
    ]
    planted = [p for p in [*hydra_files, *folder.glob("*.log")] if p.is_symlink()]
    if planted:
        raise ConfigError(
            f"hydra.run.dir ({str(folder)!r}) holds links where Hydra writes "
            f"({', '.join(p.name for p in planted)}): nothing is written through a planted link; remove "
            "them or choose another folder"
        )
    held = [n for n in JOB_FILES if (folder / n).exists()] + [p.name for p in folder.glob("seed*")]
    if held and not config.get("resume"):
        raise ConfigError(
            f"hydra.run.dir ({str(folder)!r}) is another job's folder (it holds "
            f"{', '.join(sorted(held)[:4])}): Hydra would write its .hydra/ and log over that job's; leave "
            "hydra.run.dir at its default (a new folder), or resume=<its checkpoint.pt> to continue that job"
        )
