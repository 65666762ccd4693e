"""The config a job trains, derived once from Hydra's composition and the job's command line, in the three
forms setup reads: the composed config (what the components are built from), its typed settings, and its
resolved record (what the runs log as parameters and the job saves as config.yaml and .hydra/config.yaml).
None of them is rewritten once derived: the settings are frozen dataclasses (``schema``), the record is
made whole in one step, and the three travel together in a frozen record.

Interface:
- ``TrainedConfig``: ``composed``, ``settings`` (``schema.TopLevel``) and ``resolved``.
- ``trained_config(cfg, overrides)``: the three derived, the command line's choices and ``smoke`` applied
  and the whole checked (``validation.validate``) first.
- ``resolved_record(composed)``: the record of a composed config: resolved, without Hydra's section, a
  store's user and password left out of ``tracking_uri``.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf

from dqnrepro.config.choices import apply_command_line_choices, check_deletions
from dqnrepro.config.schema import TopLevel
from dqnrepro.config.smoke import apply_smoke
from dqnrepro.config.validation import validate
from dqnrepro.uris import without_credentials


@dataclass(frozen=True)
class TrainedConfig:
    """The config as a job trains it; each form derived once, from the one before it."""

    composed: DictConfig  # Hydra's, the command line's choices and smoke applied: what the job builds
    settings: TopLevel  # its plain sections, typed and validated
    resolved: dict  # its record: what is logged and saved


def trained_config(cfg: DictConfig, overrides: list[str]) -> TrainedConfig:
    """The config a job given ``overrides`` trains, from Hydra's ``cfg``: refused (``ConfigError``) before
    anything is built where a value cannot work."""
    check_deletions(overrides)
    composed = apply_smoke(apply_command_line_choices(cfg, overrides))
    settings = validate(composed)
    return TrainedConfig(composed, settings, resolved_record(composed))


def resolved_record(composed: DictConfig) -> dict:
    """The composed config resolved, as the job logs and saves it: Hydra's section left out, and of
    ``tracking_uri`` what is logged of a store (no user or password)."""
    resolved = OmegaConf.to_container(composed, resolve=True)
    assert isinstance(resolved, dict)
    return {
        key: without_credentials(str(value)) if key == "tracking_uri" and value else value
        for key, value in resolved.items()
        if key != "hydra"
    }
