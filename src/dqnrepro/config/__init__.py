"""The config from composition to the form a job trains: a bad value stops the program before anything
is built or logged, with the key, the value and what is allowed.

Where each idea lives (imports run down this list, never up):
- ``before_hydra``: what must hold before Hydra writes anything (``check_before_hydra``).
- ``trained``: the config a job trains, derived once and never rewritten (``TrainedConfig``,
  ``trained_config``: the composed config, its typed settings, its resolved record).
- ``choices``: the option each group takes: an option's file, the config of no choice, a choice made on
  the command line (``option_file``, ``default_config``, ``apply_command_line_choices``,
  ``check_deletions``).
- ``smoke``: ``smoke=true``, any preset cut to seconds (``apply_smoke``, ``SMOKE_SETTINGS``).
- ``validation``: the composed config checked, its plain sections typed (``validate``, ``check_name``,
  ``check_device``).
- ``components``: the ``_target_`` rules: registered components only, each group's keys its component's
  declared settings, building (``COMPONENT_GROUPS``, ``RUNTIME_ARGS``, ``resolve_target``,
  ``check_targets``, ``check_component_keys``, ``build``).
- ``schema``: the plain sections as frozen dataclasses (``TopLevel`` and its sections).
- ``variant``: which keys decide what the agents learn and which are bookkeeping (``NON_VARIANT_KEYS``,
  ``BOOKKEEPING_KEYS``, ``is_under``, ``settings_text``).

Interface (what callers outside the package use; each name from the module above):
``ConfigError`` (``dqnrepro.errors``), ``CONF_DIR`` (``dqnrepro.config_files``), ``check_before_hydra``,
``TrainedConfig``, ``trained_config``, ``apply_command_line_choices``, ``option_file``,
``default_config``, ``check_deletions``, ``apply_smoke``, ``validate``, ``check_name``, ``check_device``,
``COMPONENT_GROUPS``, ``resolve_target``, ``check_targets``, ``check_component_keys``, ``build``,
``TopLevel``, ``NON_VARIANT_KEYS``, ``BOOKKEEPING_KEYS``, ``is_under``.
"""

from dqnrepro.config.before_hydra import check_before_hydra
from dqnrepro.config.choices import apply_command_line_choices, check_deletions, default_config, option_file
from dqnrepro.config.components import (
    COMPONENT_GROUPS,
    build,
    check_component_keys,
    check_targets,
    resolve_target,
)
from dqnrepro.config.schema import TopLevel
from dqnrepro.config.smoke import apply_smoke
from dqnrepro.config.trained import TrainedConfig, trained_config
from dqnrepro.config.validation import check_device, check_name, validate
from dqnrepro.config.variant import BOOKKEEPING_KEYS, NON_VARIANT_KEYS, is_under
from dqnrepro.config_files import CONF_DIR
from dqnrepro.errors import ConfigError

__all__ = [
    "BOOKKEEPING_KEYS",
    "COMPONENT_GROUPS",
    "CONF_DIR",
    "NON_VARIANT_KEYS",
    "ConfigError",
    "TopLevel",
    "TrainedConfig",
    "apply_command_line_choices",
    "apply_smoke",
    "build",
    "check_before_hydra",
    "check_component_keys",
    "check_deletions",
    "check_device",
    "check_name",
    "check_targets",
    "default_config",
    "is_under",
    "option_file",
    "resolve_target",
    "trained_config",
    "validate",
]
