"""Hydra multirun into MLflow: one parent run per sweep, each job's agents nested under it.

``SweepCallback`` runs in the launching process. Before any job starts it creates the MLflow store
(schema and experiment) and the sweep's parent run, so N parallel jobs never race on a fresh SQLite
database's migration, and hands the parent run to the jobs through the environment (inherited by
joblib's worker processes, Submitit's jobs and a local Ray cluster). Each job writes a small record
of how it ended; at the end the callback prints the sweep's summary, every failed job included (Hydra
itself reports only the first), logs it to the parent run, and exits non-zero if any job failed.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from dqnrepro.config.before_hydra import check_before_hydra
from dqnrepro.errors import ConfigError
from dqnrepro.expansion import check_every_job
from dqnrepro.hydra_folder import defer_run_folder
from dqnrepro.resume import check_auto_roots
from dqnrepro.summary import iqm
from dqnrepro.tracking import Tracker, redact_overrides, resolve_tracking_uri

if TYPE_CHECKING:  # pandas is imported by the sweep's summary alone: a job does not need it
    import pandas as pd

ENV_VAR = "DQNREPRO_SWEEP"


@dataclass
class SweepContext:
    """What every job of a sweep shares; travels as JSON in the DQNREPRO_SWEEP environment variable."""

    study: str
    tracking_uri: str
    experiment_name: str
    parent_run_id: str
    records_dir: str  # where each job leaves its JobRecord
    # the launch's overrides that every job shares (no sweep syntax): a job's runs are named by the rest
    fixed_overrides: list[str] = field(default_factory=list)

    def job_label(self, variant: str) -> str:
        """What sets a job apart in the sweep: its variant's overrides of keys the launch does not fix ("" if
        none). By key: Hydra hands a job its overrides re-spelled (``smoke=true`` becomes ``smoke=True``)."""
        fixed = {_key(o) for o in self.fixed_overrides}
        return " ".join(o for o in variant.split() if _key(o) not in fixed and o != "default")

    @classmethod
    def from_env(cls) -> SweepContext | None:
        raw = os.environ.get(ENV_VAR)
        return cls(**json.loads(raw)) if raw else None


def _key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


@dataclass
class JobRecord:
    job_num: int
    overrides: list[str]
    variant: str = ""
    status: str = "FAILED"  # FINISHED | FAILED
    reason: str = ""
    objective: float = float("nan")
    final_evals: list[float] = field(default_factory=list)
    run_ids: list[str] = field(default_factory=list)
    solved: list[bool] = field(default_factory=list)  # per agent: its final greedy eval >= the env's score
    wall_time_s: float = float("nan")

    def write(self, records_dir: str | Path) -> None:
        path = Path(records_dir) / f"job{self.job_num:05d}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(asdict(self)))
        tmp.replace(path)


def read_records(records_dir: str | Path) -> list[JobRecord]:
    return [JobRecord(**json.loads(p.read_text())) for p in sorted(Path(records_dir).glob("job*.json"))]


def summarize(records: list[JobRecord]) -> pd.DataFrame:
    """One row per variant: jobs, agents, failures and the objective (IQM of all its agents' final evals)."""
    import pandas as pd

    rows = []
    for variant in sorted({r.variant for r in records}):
        jobs = [r for r in records if r.variant == variant]
        evals = np.array([e for r in jobs if r.status == "FINISHED" for e in r.final_evals])
        solved = [s for r in jobs if r.status == "FINISHED" for s in r.solved]
        rows.append(
            {
                "variant": variant,
                "jobs": len(jobs),
                "failed": sum(r.status != "FINISHED" for r in jobs),
                "agents": int(evals.size),
                "solved": int(sum(solved)),
                "objective_iqm_final_eval": iqm(evals) if evals.size else float("nan"),
                "mean_final_eval": float(evals.mean()) if evals.size else float("nan"),
            }
        )
    return pd.DataFrame(rows)


def network_interfaces() -> list[str]:
    """The interfaces of this process's network namespace (not /sys/class/net, which shows the host's)."""
    return sorted(name for _, name in socket.if_nameindex())


def refuse_exposed_ray(config: DictConfig) -> None:
    """Ray's processes (gcs_server, raylet, dashboard agent, workers) listen on every address whatever
    ray.init is told; a local Ray sweep runs only where the loopback is the sole interface (a network
    namespace such as ``unshare -n``), unless ``ray_accept_exposure=true`` says the user accepts it."""
    launcher = str(config.hydra.launcher.get("_target_", ""))
    if "ray" not in launcher.lower() or config.get("ray_accept_exposure"):
        return
    interfaces = network_interfaces()
    if interfaces and interfaces != ["lo"]:
        print(
            "dqnrepro: configuration error: hydra/launcher=ray_local starts Ray processes that listen on "
            f"every network address, and this machine has interfaces {interfaces} besides the loopback. "
            "Run the sweep inside a loopback-only network namespace (e.g. unshare -n, then ip link set lo "
            "up), or add ray_accept_exposure=true to accept that Ray's ports are reachable",
            file=sys.stderr,
        )
        sys.exit(2)


def _refuse_before_hydra(config: DictConfig, run_dir: bool) -> None:
    """``before_hydra.check_before_hydra``, said in one line as the entry point says a configuration error."""
    try:
        check_before_hydra(config, run_dir)
        check_auto_roots(config)  # resume=auto's search, judged before a run folder is made
    except ConfigError as err:
        print(f"dqnrepro: configuration error: {err}", file=sys.stderr)
        sys.exit(2)


def _plan_and_exit(config: DictConfig, multirun: bool) -> None:
    """``plan=true``: the launch's estimate (``plan.py``), then exit 0 with nothing written."""
    if config.get("plan") is not True:
        if config.get("plan") not in (False, None):
            print(
                f"dqnrepro: configuration error: plan ({config.get('plan')!r}) must be true or false",
                file=sys.stderr,
            )
            sys.exit(2)
        return
    from dqnrepro.plan import plan_launch

    try:
        print(plan_launch(config, multirun))
    except ConfigError as err:
        print(f"dqnrepro: configuration error: {err}", file=sys.stderr)
        sys.exit(2)
    except Exception as err:  # never a launch in its place: Hydra would only warn and train for real
        print(f"dqnrepro: plan: {type(err).__name__}: {err}", file=sys.stderr)
        sys.exit(1)
    sys.exit(0)


class SweepCallback(Callback):
    """Registered in conf/train.yaml under hydra.callbacks: the checks before Hydra writes (a run or a
    multirun), then a multirun's MLflow parent run."""

    def __init__(self) -> None:
        self.context: SweepContext | None = None
        self.tracker: Tracker | None = None

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        """A single run: judged before Hydra makes or writes its run folder, which the job makes once it is
        accepted (``hydra_folder``)."""
        _refuse_before_hydra(config, run_dir=True)
        _plan_and_exit(config, multirun=False)
        defer_run_folder(config)

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        _refuse_before_hydra(config, run_dir=False)  # before the store and the parent run
        refuse_exposed_ray(config)
        _plan_and_exit(config, multirun=True)
        try:  # every job, as its run will check it: a bad value in job 7 stops the sweep before job 0
            check_every_job(config)
        except ConfigError as err:
            print(f"dqnrepro: configuration error: {err}", file=sys.stderr)
            sys.exit(2)
        name = str(config.experiment_name)
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        study = str(config.study) if config.get("study") else f"{name}-sweep-{stamp}"
        uri = resolve_tracking_uri(config.get("tracking_uri"))
        # Creating the client and experiment here builds the store's schema once, before any job.
        self.tracker = Tracker(uri, name)
        parent = self.tracker.client.create_run(
            self.tracker.experiment_id,
            run_name=sweep_run_name(name, config),
            tags={
                "study": study,
                "sweep": "parent",
                "overrides": " ".join(redact_overrides(list(config.hydra.overrides.task)))[:5000],
            },
        )
        records_dir = Path(str(config.hydra.sweep.dir)).resolve() / ".dqnrepro-jobs"
        records_dir.mkdir(parents=True, exist_ok=True)
        fixed, swept = split_overrides(list(config.hydra.overrides.task))
        swept.update(searched_params(config))
        log_sweep_params(self.tracker.client, parent.info.run_id, swept, fixed)
        self.context = SweepContext(study, uri, name, parent.info.run_id, str(records_dir), fixed)
        os.environ[ENV_VAR] = json.dumps(asdict(self.context))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if self.context is None or self.tracker is None:
            return
        ctx, client = self.context, self.tracker.client
        records = read_records(ctx.records_dir)
        table = summarize(records)
        failed = [r for r in records if r.status != "FINISHED"]
        table_path = Path(ctx.records_dir) / "sweep_summary.csv"
        table.to_csv(table_path, index=False)
        client.log_artifact(ctx.parent_run_id, str(table_path))
        log_sweep_metrics(client, ctx, table)
        client.set_tag(ctx.parent_run_id, "jobs", str(len(records)))
        client.set_tag(ctx.parent_run_id, "failed_jobs", str(len(failed)))
        client.set_terminated(
            ctx.parent_run_id, "FAILED" if failed and len(failed) == len(records) else "FINISHED"
        )
        print(format_summary(ctx, records, table))
        os.environ.pop(ENV_VAR, None)
        if failed:
            sys.exit(1)


def sweep_run_name(name: str, config: DictConfig) -> str:
    """``cartpole/sweep seed=0,1 learner=dqn,qr``: the parent run named by what its sweep sweeps."""
    _, swept = split_overrides(list(config.hydra.overrides.task))
    swept.update(searched_params(config))
    what = " ".join(f"{k.lstrip('+~')}={v}" for k, v in swept.items())
    return f"{name}/sweep {what}"[:120].rstrip() if what else f"{name}/sweep"


def split_overrides(overrides: list[str]) -> tuple[list[str], dict[str, str]]:
    """A launch's overrides: the ones every job shares, and the swept ones (key -> what it sweeps)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    fixed, swept = [], {}
    for text, parsed in zip(overrides, OverridesParser.create().parse_overrides(overrides), strict=True):
        if parsed.is_sweep_override():
            swept[parsed.get_key_element()] = text.split("=", 1)[1]
        else:
            fixed.append(text)
    return fixed, swept


def searched_params(config: DictConfig) -> dict[str, str]:
    """An Optuna search's parameters (``hydra.sweeper.params``), as the sweep's YAML states them."""
    params = config.hydra.sweeper.get("params") if "sweeper" in config.hydra else None
    return {str(k): str(v) for k, v in (params or {}).items()}


def log_sweep_params(client: Any, run_id: str, swept: dict[str, str], fixed: list[str]) -> None:
    """The parent run's params: each swept key with what it sweeps, each shared override's value."""
    from mlflow.entities import Param

    params = {key.lstrip("+~"): values for key, values in swept.items()}
    for text in fixed:
        key, _, value = text.partition("=")
        params.setdefault(key.lstrip("+~"), value)
    client.log_batch(run_id, params=[Param(k[:250], str(v)[:6000]) for k, v in params.items()])


def log_sweep_metrics(client: Any, ctx: SweepContext, table: pd.DataFrame) -> None:
    """The parent run's metrics: per variant (``v<i>/...``, its overrides in tag ``v<i>``) the IQM and mean
    of its agents' final greedy evals and its solved share; overall the best variant's IQM."""
    from mlflow.entities import Metric, RunTag

    now = int(datetime.now().timestamp() * 1000)
    metrics, tags = [], []
    for i, row in enumerate(table.itertuples(index=False)):
        agents = max(int(row.agents), 1)
        values = {
            "iqm_final_eval": row.objective_iqm_final_eval,
            "mean_final_eval": row.mean_final_eval,
            "solved_fraction": row.solved / agents,
            "agents": row.agents,
            "failed_jobs": row.failed,
        }
        metrics += [Metric(f"v{i}/{k}", float(v), now, 0) for k, v in values.items() if np.isfinite(v)]
        tags.append(RunTag(f"v{i}", (ctx.job_label(str(row.variant)) or str(row.variant))[:5000]))
    finite = table["objective_iqm_final_eval"].dropna() if len(table) else table
    if len(finite):
        metrics.append(Metric("best_iqm_final_eval", float(finite.max()), now, 0))
        metrics.append(
            Metric("solved_fraction", float(table["solved"].sum() / max(table["agents"].sum(), 1)), now, 0)
        )
    client.log_batch(ctx.parent_run_id, metrics=metrics, tags=tags)


def format_summary(ctx: SweepContext, records: list[JobRecord], table: pd.DataFrame) -> str:
    lines = [
        f"sweep {ctx.study!r}: {len(records)} job(s), {len(table)} variant(s), "
        f"{sum(r.status != 'FINISHED' for r in records)} failed"
    ]
    # Show each variant by what sets it apart; the overrides all of them share are printed once.
    tokens = [set(v.split()) for v in table["variant"]] if len(table) else []
    shared = set.intersection(*tokens) if len(tokens) > 1 else set()
    if shared:
        lines.append(f"  shared overrides: {' '.join(sorted(shared))}")
    shown = table.assign(
        variant=[" ".join(t for t in v.split() if t not in shared) or "-" for v in table["variant"]]
    )
    import pandas as pd

    with pd.option_context("display.max_colwidth", 80, "display.width", 200):
        lines.append(shown.to_string(index=False, float_format=lambda v: f"{v:.1f}"))
    for r in records:
        if r.status != "FINISHED":
            lines.append(f"  FAILED job {r.job_num} ({' '.join(r.overrides)}): {r.reason}")
    lines.append(
        f"  MLflow: {ctx.tracking_uri}, experiment {ctx.experiment_name!r}, parent run {ctx.parent_run_id}"
    )
    lines.append("  compare the runs: make ui")
    return "\n".join(lines)
