"""A launch's jobs as Hydra will launch them, and each distinct config among them composed and checked once.

    jobs_of(config, multirun)   every job's overrides, in Hydra's order, and what the sweeper is (Hydra's
                                basic sweeper's expansion, or an Optuna search's corners)
    checked_jobs(jobs)          per job, its config composed, the command line's choices applied and
                                validated as its own run would be; jobs that differ by their seed alone
                                are one config, composed once (a 10,000-seed sweep is one composition)
    check_every_job(config)     a multirun's jobs, all judged before its store, parent run or any job
                                starts; a refused one is named by its number and what sets it apart

``plan=true`` (``plan.py``) times the distinct configs; the sweep callback (``sweep.py``) refuses a
sweep with one bad job before the first one trains.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf

from dqnrepro.config.before_hydra import check_before_hydra
from dqnrepro.config.choices import apply_command_line_choices
from dqnrepro.config.smoke import apply_smoke
from dqnrepro.config.validation import validate
from dqnrepro.errors import ConfigError


def sweep_overrides(config: DictConfig) -> list[str]:
    """The command line's task overrides, ``plan`` taken out (a pilot is a run of its own)."""
    return [o for o in config.hydra.overrides.task if o.split("=", 1)[0].lstrip("+~") != "plan"]


def jobs_of(config: DictConfig, multirun: bool) -> tuple[list[list[str]], str]:
    """Every job's overrides, in the order Hydra launches them, and what the sweeper is."""
    overrides = sweep_overrides(config)
    if not multirun:
        return [overrides], "one run"
    sweeper = str(OmegaConf.select(config, "hydra.sweeper._target_") or "")
    if "optuna" in sweeper.lower() or "Optuna" in sweeper:
        return optuna_corners(config, overrides), "optuna"
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    params = OmegaConf.select(config, "hydra.sweeper.params") or {}
    extra = [f"{k}={v}" for k, v in params.items()]
    parsed = OverridesParser.create().parse_overrides([*extra, *overrides])
    batches = BasicSweeper.split_arguments(parsed, None)
    return [list(job) for batch in batches for job in batch], "basic"


def optuna_corners(config: DictConfig, overrides: list[str]) -> list[list[str]]:
    """An Optuna search's cost runs between the corners of its space: every parameter at its first (or
    lowest) value, and every one at its last (or highest)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import ChoiceSweep, IntervalSweep, RangeSweep

    params = OmegaConf.select(config, "hydra.sweeper.params") or {}
    parsed = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    corners: list[list[str]] = [[], []]
    for o in parsed:
        value = o.value()
        if isinstance(value, ChoiceSweep):
            ends = [value.list[0], value.list[-1]]
        elif isinstance(value, IntervalSweep):
            ends = [value.start, value.end]
        elif isinstance(value, RangeSweep):
            ends = [value.start, value.stop]
        else:
            ends = [value, value]
        for corner, end in zip(corners, ends, strict=True):
            corner.append(f"{o.get_key_element()}={_override_text(end)}")
    fixed = [o for o in overrides if "," not in o]
    return [[*fixed, *corner] for corner in corners]


def _override_text(value: object) -> str:
    if isinstance(value, list | tuple):
        return "[" + ",".join(_override_text(v) for v in value) + "]"
    return str(value)


@dataclass(frozen=True)
class CheckedJob:
    number: int  # in Hydra's order
    overrides: list[str]
    distinct: int  # which distinct config it is (jobs differing by their seed alone share one)
    resolved: dict


def _without_seed(overrides: list[str]) -> tuple[str, ...]:
    return tuple(o for o in overrides if o.partition("=")[0].lstrip("+~") != "seed")


class JobRefused(ConfigError):
    """A job of the launch refused: its message is the check's own; ``number`` and ``overrides`` say which."""

    def __init__(self, number: int, overrides: list[str], err: ConfigError) -> None:
        super().__init__(str(err))
        self.number, self.overrides = number, overrides


def checked_jobs(jobs: list[list[str]]) -> Iterator[CheckedJob]:
    """Each job composed (Hydra's ``compose``, inside the launch's Hydra) and checked as its run would be;
    raises ``JobRefused`` for the first one refused."""
    from hydra import compose

    distinct: dict[tuple[str, ...], tuple[int, dict]] = {}
    for number, overrides in enumerate(jobs):
        key = _without_seed(overrides)
        if key not in distinct:
            try:
                cfg = compose(config_name="train", overrides=[*overrides, "plan=false"])
                cfg = apply_smoke(apply_command_line_choices(cfg, overrides))  # as the job will see it
                check_before_hydra(cfg, run_dir=False)
                resolved = OmegaConf.to_container(cfg, resolve=True)
                assert isinstance(resolved, dict)
                validate(cfg)
            except ConfigError as err:
                raise JobRefused(number, overrides, err) from None
            distinct[key] = (len(distinct), resolved)
        index, resolved = distinct[key]
        yield CheckedJob(number, overrides, index, resolved)


def check_every_job(config: DictConfig) -> int:
    """A multirun's every job judged up front; returns how many distinct configs it has."""
    jobs, _ = jobs_of(config, multirun=True)
    try:
        return len({checked.distinct for checked in checked_jobs(jobs)})
    except JobRefused as err:
        raise ConfigError(f"{which_job(err, jobs)}: {err}; no job of the sweep has started") from None


def which_job(err: JobRefused, jobs: list[list[str]]) -> str:
    """``sweep job #7 (agent.gamma=1.5)``: its number and the overrides that set it apart from the others."""
    if len(jobs) == 1:
        return "the job"
    shared = set.intersection(*(set(j) for j in jobs))
    own = " ".join(o for o in err.overrides if o not in shared) or "its overrides"
    return f"sweep job #{err.number} ({own})"
