"""Hydra sweeper that drives an Optuna study by ask-and-tell, one batch of trials per launch.

Hydra's published optuna sweeper (hydra-optuna-sweeper 1.3.0) requires optuna < 3, whose SQLite
storage fails under SQLAlchemy 2, and SQLAlchemy 1.4 in turn breaks MLflow 3's server. This sweeper
keeps the same search-space syntax (Hydra's override grammar) on a current Optuna:

    params:
      optimizer.lr: tag(log, interval(1e-4, 3e-3))   # FloatDistribution(log=True)
      agent.gradient_steps: tag(int, interval(1, 4))  # IntDistribution
      agent.batch_size: choice(32, 64, 128)           # CategoricalDistribution
      network.hidden_sizes: choice([64,64], [128,128])
      replay.capacity: range(10000, 100001, 10000)    # IntDistribution(step)

The study lives in ``storage`` (an RDB URL) under ``study_name`` and is loaded if it exists, so
running the same search again adds ``n_trials`` trials to it. A trial whose job failed or returned
a non-finite value is told to Optuna as FAIL.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING, Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep, IntervalSweep, Override, RangeSweep
from hydra.core.plugins import Plugins
from hydra.core.utils import JobStatus
from hydra.plugins.launcher import Launcher
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig

if TYPE_CHECKING:
    import optuna

log = logging.getLogger(__name__)

# Optuna is imported where a sweep uses it: Hydra imports every plugin module at every job's start,
# and Optuna's import would be a noticeable part of a short job's start-up.
SAMPLERS = ("tpe", "random")


def make_sampler(name: str, seed: int | None) -> optuna.samplers.BaseSampler:
    import optuna

    return {"tpe": optuna.samplers.TPESampler, "random": optuna.samplers.RandomSampler}[name](seed=seed)


def _as_choice(value: Any) -> Any:
    """Optuna's categorical choices must be None/bool/int/float/str: others travel as override text."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(str(v) for v in value) + "]"
    return str(value)


def distribution(override: Override) -> optuna.distributions.BaseDistribution:
    """The Optuna distribution of one ``key=sweep`` override (choice, interval or range; tag 'log')."""
    import optuna

    sweep = override.value()
    if isinstance(sweep, ChoiceSweep):
        return optuna.distributions.CategoricalDistribution([_as_choice(v) for v in sweep.list])
    if isinstance(sweep, IntervalSweep):
        assert sweep.start is not None and sweep.end is not None
        log_scale = "log" in sweep.tags
        if "int" in sweep.tags:  # Hydra's interval() always parses as floats
            return optuna.distributions.IntDistribution(int(sweep.start), int(sweep.end), log=log_scale)
        return optuna.distributions.FloatDistribution(float(sweep.start), float(sweep.end), log=log_scale)
    if isinstance(sweep, RangeSweep):
        start, stop, step = sweep.start, sweep.stop, sweep.step
        assert start is not None and stop is not None
        if all(isinstance(v, int) for v in (start, stop, step)):
            return optuna.distributions.IntDistribution(int(start), int(stop) - 1, step=int(step))
        return optuna.distributions.FloatDistribution(float(start), float(stop), step=float(step))
    raise ValueError(
        f"hydra.sweeper.params.{override.key_or_group} ({override.input_line}): use choice(...), "
        "interval(a, b), range(a, b, step), optionally inside tag(log, ...)"
    )


class OptunaSweeper(Sweeper):
    def __init__(
        self,
        direction: str = "maximize",
        study_name: str | None = None,
        storage: str | None = None,
        n_trials: int = 20,
        n_jobs: int = 1,
        sampler: str = "tpe",
        seed: int | None = None,
        params: dict[str, str] | None = None,
    ) -> None:
        if direction not in ("maximize", "minimize"):
            raise ValueError(f"hydra.sweeper.direction ({direction!r}) must be maximize or minimize")
        if sampler not in SAMPLERS:
            raise ValueError(f"hydra.sweeper.sampler ({sampler!r}) must be one of {sorted(SAMPLERS)}")
        if n_trials < 1 or n_jobs < 1:
            raise ValueError(f"hydra.sweeper.n_trials ({n_trials}) and n_jobs ({n_jobs}) must be >= 1")
        self.direction, self.study_name, self.storage = direction, study_name, storage
        self.n_trials, self.n_jobs = n_trials, n_jobs
        self.sampler, self.seed = sampler, seed
        self.params = dict(params or {})
        self.job_idx = 0
        self.launcher: Launcher | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config = config
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config
        )

    def sweep(self, arguments: list[str]) -> None:
        import optuna

        parser = OverridesParser.create()
        given = parser.parse_overrides(arguments)
        fixed = [str(o.input_line) for o in given if not o.is_sweep_override()]
        space_overrides = [parser.parse_override(f"{k}={v}") for k, v in self.params.items()]
        space_overrides += [o for o in given if o.is_sweep_override()]  # sweeps on the command line join in
        space = {o.key_or_group: distribution(o) for o in space_overrides}
        study = optuna.create_study(
            study_name=self.study_name,
            storage=self.storage,
            direction="maximize" if self.direction == "maximize" else "minimize",
            sampler=make_sampler(self.sampler, self.seed),
            load_if_exists=True,
        )
        log.info(
            f"Optuna study {study.study_name!r}: {len(study.trials)} earlier trial(s), adding {self.n_trials}"
        )
        done = 0
        while done < self.n_trials:
            trials = [study.ask(space) for _ in range(min(self.n_jobs, self.n_trials - done))]
            batch = [tuple(fixed + [f"{k}={v}" for k, v in t.params.items()]) for t in trials]
            assert self.launcher is not None
            returns = self.launcher.launch(batch, initial_job_idx=self.job_idx)
            self.job_idx += len(batch)
            for trial, ret in zip(trials, returns, strict=True):
                value = ret.return_value if ret.status == JobStatus.COMPLETED else float("nan")
                if isinstance(value, (int, float)) and math.isfinite(value):
                    study.tell(trial, float(value))
                else:
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
            done += len(batch)
        completed = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
        if completed:
            log.info(f"Best value {study.best_value} with {study.best_params}")
