"""The option each config group takes: where an option's file is (the project's or an installed
plugin's), the config of no choice at all, and a choice made on the command line, which starts from that
option's own file.

Interface:
- ``PRESET_GROUPS``: the groups of presets, chosen with ``+group=...``.
- ``option_file(group, option)``: the YAML file of ``group=option``.
- ``default_config()``: ``conf/train.yaml`` with the options its defaults list picks, unresolved (what a
  key absent from an older checkpoint's config meant).
- ``apply_command_line_choices(cfg, overrides)``: each group chosen on the command line reloaded from its
  option's file, only the command line's own ``group.key=value`` applied on top.
- ``check_deletions(overrides)``: ``~group.key`` refused (a component's setting is set, never deleted).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf, open_dict

from dqnrepro import plugins
from dqnrepro.config.components import COMPONENT_GROUPS
from dqnrepro.config.validation import check_name
from dqnrepro.config_files import CONF_DIR  # package data; the checkout's conf/ links to it
from dqnrepro.errors import ConfigError

# groups of presets, chosen with +group=...
PRESET_GROUPS = ("experiment", "ablation", "rainbow_ablation", "hparams_search")


def apply_command_line_choices(
    cfg: DictConfig, overrides: list[str], conf_dir: Path = CONF_DIR
) -> DictConfig:
    """A group option chosen on the command line starts from that option's own defaults.

    Hydra merges an experiment preset's settings for a group (e.g. the paper's ``optimizer.lr``) into
    whatever option ends up in that group, so ``+experiment=cartpole_paper target_update=hard`` would
    carry the paper's ``tau`` into the hard update. Here the chosen option is reloaded from its YAML,
    and only the command line's own ``group.key=value`` overrides are applied on top.
    """
    parsed = OverridesParser.create().parse_overrides(overrides)
    for o in parsed:  # a group option is a file name in conf/<group>/, never a path
        if o.key_or_group in (*COMPONENT_GROUPS, *PRESET_GROUPS) and isinstance(o.value(), str):
            check_name(o.key_or_group, str(o.value()), f"an option in conf/{o.key_or_group}/")
    chosen = {
        o.key_or_group: o.value()
        for o in parsed
        if o.key_or_group in COMPONENT_GROUPS and isinstance(o.value(), str) and not o.is_delete()
    }
    if not chosen:
        return cfg
    cfg = cfg.copy()
    for group, option in chosen.items():
        node = OmegaConf.load(option_file(group, str(option), conf_dir))
        for o in parsed:
            if o.key_or_group.startswith(f"{group}.") and not o.is_delete():
                OmegaConf.update(
                    node, o.key_or_group[len(group) + 1 :], o.value(), merge=True, force_add=True
                )
        with open_dict(cfg):
            cfg[group] = node
    return cfg


def check_deletions(overrides: list[str]) -> None:
    """``~group.key`` would leave a component's setting to its class default without a word (and log no
    value for it): refused, naming it; set the value instead."""
    for o in overrides:
        key = o.split("=", 1)[0]
        if key.startswith("~") and key[1:].split(".")[0] in COMPONENT_GROUPS and "." in key:
            raise ConfigError(
                f"{key}: a component's setting is not deleted (its class's default would be used and no "
                f"value logged); set it instead, e.g. {key[1:]}=<value>"
            )


def option_file(group: str, option: str, conf_dir: Path = CONF_DIR) -> Path:
    """The file of ``group=option``: the project's, else an installed plugin's (``plugins.conf_dirs``)."""
    folders = [conf_dir, *(p.path for p in plugins.conf_dirs())] if conf_dir == CONF_DIR else [conf_dir]
    for folder in folders:
        if (folder / group / f"{option}.yaml").is_file():
            return folder / group / f"{option}.yaml"
    return conf_dir / group / f"{option}.yaml"  # Hydra has refused it by the time this is asked


def default_config(conf_dir: Path = CONF_DIR) -> dict[str, Any]:
    """The config with no preset and no override (``conf/train.yaml`` and the options its defaults list
    picks), unresolved: what a key absent from an older checkpoint's config meant."""
    root = OmegaConf.to_container(OmegaConf.load(conf_dir / "train.yaml"), resolve=False)
    assert isinstance(root, dict)
    root.pop("hydra", None)
    for entry in root.pop("defaults", []):
        if isinstance(entry, dict):
            for group, option in entry.items():
                if group in COMPONENT_GROUPS:
                    root[group] = OmegaConf.to_container(OmegaConf.load(conf_dir / group / f"{option}.yaml"))
    return {str(k): v for k, v in root.items()}
