"""A study's runs, read back from MLflow: one row per agent run, plus its per-episode scores.

Only MLflow's API is used. A run is one agent; the tags written at training time say which study,
variant and seed it belongs to. Runs that did not finish (RUNNING, FAILED, KILLED) or lack the
per-episode metric are reported and left out, never mixed in.

    default_store(), open_store(uri)     the store a report reads, opened without writing to it
    list_studies(client, experiment)     every study in the store, newest first
    load_study(client, study, ...)       a study's usable runs and episodes (``StudyRuns``), the rest
                                         listed with why
    variant_label, short_labels          a variant's readable name, and the figures' short ones
    ReportError                          what the user must fix, said in its message
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from mlflow.entities import Run, ViewType
from mlflow.tracking import MlflowClient

# what a report prints of a store, and how it asks one for a study's runs
from dqnrepro.errors import ConfigError
from dqnrepro.uris import credentials_removed, parse_store, sqlite_tables, tag_filter

EPISODE_METRIC = "episode/return"
EPISODE_STEP_METRIC = "episode/env_step"  # the env step at which each episode ended
PAGE = 1000  # runs per search page (MLflow's default maximum)


class ReportError(Exception):
    """Something the user must fix before a report can be drawn; the message says what."""


@dataclass
class StudyRuns:
    study: str
    tracking_uri: str
    runs: pd.DataFrame  # one row per usable run (see RUN_COLUMNS)
    episodes: pd.DataFrame  # long form: run_id, variant, seed, episode, score
    left_out: pd.DataFrame  # run_id, run_name, variant, seed, status, reason
    notes: list[str] = field(default_factory=list)  # metrics missing from some runs, and what was used
    shared_overrides: str = ""  # overrides every variant has: left out of the labels, said once


RUN_COLUMNS = [
    "run_id",
    "run_name",
    "experiment",
    "variant",
    "label",
    "seed",
    "success_score",
    "solved_score",
    "final_eval",
    "wall_time_s",
    "env_steps",
    "env_steps_per_s",
    "core_s",  # the agent's share of its job's CPU seconds (NaN: a run from before they were kept)
    # until its first periodic greedy eval reached the threshold (NaN: not solved, or not kept)
    "time_to_solve_env_steps",
    "time_to_solve_wall_s",
    "time_to_solve_core_s",
    "start_time",
]
COST_METRICS = ("core_s", "time_to_solve_env_steps", "time_to_solve_wall_s", "time_to_solve_core_s")


MLFLOW_TABLES = {"experiments", "runs"}  # what every MLflow SQLite store holds


def _check_sqlite_store(path: Path, key: str) -> None:
    """A report only reads: the file must already be an MLflow store (MLflow would write its schema
    into an empty or foreign file). Looked at read-only (``uris.sqlite_tables``)."""
    if not path.is_file():
        raise ReportError(
            f"no MLflow store at {path}: train first (make train, make study) or point "
            "STORE=... / --store / MLFLOW_TRACKING_URI at an existing store"
        )
    try:
        tables = sqlite_tables(path, timeout=5.0)
    except OSError as err:
        raise ReportError(f"{key} {err}; it is left as it is") from None
    if tables is None:
        raise ReportError(f"{key} {path} is an empty file, not an MLflow store; it is left as it is")
    if not tables >= MLFLOW_TABLES:
        shown = ", ".join(sorted(tables)[:5]) or "none"
        raise ReportError(f"{key} {path} is an SQLite database but not an MLflow store (its tables: {shown})")


def default_store() -> str:
    """The store a report reads without --store: MLFLOW_TRACKING_URI, else ./mlflow.db."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def open_store(tracking_uri: str, key: str = "--store") -> MlflowClient:
    """A client on an existing store, read without writing: a missing, empty or foreign SQLite file, a
    file store's missing folder or an unreachable server is an error here (MLflow itself would create an
    empty store, or wait minutes on a server that does not answer). The store is parsed once
    (``uris.parse_store``): an SQLite store is checked, and then opened, as its real file."""
    try:
        store = parse_store(tracking_uri, key)
    except ConfigError as err:
        raise ReportError(str(err)) from None
    if store.sqlite_file is not None:
        _check_sqlite_store(store.sqlite_file, key)
    elif store.scheme == "file":
        folder = Path(store.identity.removeprefix("file://"))
        if not folder.is_dir():
            raise ReportError(f"{key} {store.shown}: no MLflow file store there (no such folder)")
    elif store.scheme.startswith("http"):  # a server that does not answer is named within seconds
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
        os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", "10")
    client = MlflowClient(tracking_uri=store.uri)
    try:
        client.search_experiments(max_results=1)
    except Exception as err:
        raise ReportError(
            f"cannot read the MLflow store {store.shown}: {type(err).__name__}: "
            f"{credentials_removed(str(err))[:300]}"
        ) from None
    return client


def _search(client: MlflowClient, experiment_ids: list[str], filter_string: str) -> list[Run]:
    runs: list[Run] = []
    token = None
    while True:
        page = client.search_runs(
            experiment_ids,
            filter_string,
            ViewType.ACTIVE_ONLY,
            max_results=PAGE,
            order_by=["attributes.start_time ASC"],
            page_token=token,
        )
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def _experiments(client: MlflowClient, experiment: str | None) -> dict[str, str]:
    """experiment id -> name; only the named one if given (an unknown name lists the known ones)."""
    found = {e.experiment_id: e.name for e in client.search_experiments(ViewType.ACTIVE_ONLY)}
    if experiment is None:
        return found
    chosen = {i: n for i, n in found.items() if n == experiment}
    if not chosen:
        names = ", ".join(sorted(found.values())) or "none"
        raise ReportError(f"no experiment {experiment!r} in the store; its experiments: {names}")
    return chosen


def list_studies(client: MlflowClient, experiment: str | None = None) -> pd.DataFrame:
    """Every study in the store (or in one experiment): runs per status, newest first."""
    experiments = _experiments(client, experiment)
    rows = [
        {
            "study": r.data.tags["study"],
            "experiment": experiments[r.info.experiment_id],
            "status": r.info.status,
            "start_time": r.info.start_time,
            "smoke": r.data.tags.get("smoke") == "true",
        }
        for r in _search(client, list(experiments), "")
        if "study" in r.data.tags and r.data.tags.get("sweep") != "parent"
    ]
    if not rows:
        return pd.DataFrame(columns=["study", "experiments", "runs", "finished", "newest", "smoke"])
    df = pd.DataFrame(rows)
    return (
        df.groupby("study")
        .agg(
            experiments=("experiment", lambda s: ", ".join(sorted(set(s)))),
            runs=("status", "size"),
            finished=("status", lambda s: int((s == "FINISHED").sum())),
            newest=("start_time", "max"),
            smoke=("smoke", "all"),  # every run a smoke=true check: not a study to report unless asked
        )
        .reset_index()
        .sort_values("newest", ascending=False, ignore_index=True)
    )


def _overrides(variant: str) -> list[str]:
    return [t for t in variant.split() if not t.lstrip("+").startswith("experiment=") and t != "default"]


def variant_label(experiment: str, variant: str, shared: frozenset[str] = frozenset()) -> str:
    """A readable name: the experiment preset, then the overrides that set the variant apart."""
    return " ".join([experiment, *(t for t in _overrides(variant) if t not in shared)])


def short_labels(labels: list[str]) -> dict[str, str]:
    """Names for figure legends: the words every label shares left out (a label left empty keeps its
    preset's name), and ``group=value`` shown as ``value`` where every label picks from that config
    group (``ablation_cartpole ablation=all`` among the ablation's variants is ``all``). The full
    labels when two short ones would coincide."""
    if len(labels) < 2:
        return {label: label for label in labels}
    words = [label.split() for label in labels]
    common = frozenset.intersection(*(frozenset(w) for w in words))

    def every_label_sets(key: str) -> bool:
        return all(any(t.lstrip("+").startswith(f"{key}=") for t in w) for w in words)

    short = {}
    for label, w in zip(labels, words, strict=True):
        kept = []
        for token in (t for t in w if t not in common):
            key, sep, value = token.lstrip("+").partition("=")
            kept.append(value if sep and "." not in key and every_label_sets(key) else token)
        short[label] = " ".join(kept) or w[0]
    return short if len(set(short.values())) == len(labels) else {label: label for label in labels}


def _metric_history(client: MlflowClient, run_id: str, key: str) -> pd.Series:
    """The whole history of one metric in one call, by step (a repeated step keeps its last value)."""
    points = client.get_metric_history(run_id, key)
    if not points:
        return pd.Series(dtype=float)
    s = pd.Series([p.value for p in points], index=[p.step for p in points], dtype=float)
    return s[~s.index.duplicated(keep="last")].sort_index()


def _number(value: str | None) -> float:
    try:
        return float(value) if value is not None else float("nan")
    except ValueError:
        return float("nan")


def load_study(
    client: MlflowClient,
    study: str | None,
    experiment: str | None = None,
    tracking_uri: str = "",
    include_smoke: bool = False,
) -> StudyRuns:
    """A study's usable runs and their episodes (``study`` None: every launch of ``experiment`` as one
    study), with every run left out listed and why, and what some runs lacked said once in ``notes``."""
    experiments = _experiments(client, experiment)
    study, found = _study_runs(client, experiments, study, experiment)
    rows, episodes, left_out = [], [], []
    missing: dict[str, list[str]] = {}
    shared = _shared_overrides(found)
    for r in found:
        tags = r.data.tags
        variant = tags.get("variant", "default")
        seed_tag = tags.get("seed", "")
        seed = int(seed_tag) if seed_tag.lstrip("-").isdigit() else -1
        base = {"run_id": r.info.run_id, "run_name": r.info.run_name, "variant": variant, "seed": seed}
        scores = pd.Series(dtype=float)
        reason = _unusable(r, include_smoke)
        if reason is None:
            scores = _metric_history(client, r.info.run_id, EPISODE_METRIC)
            reason = f"no {EPISODE_METRIC} metric (not a dqnrepro run?)" if scores.empty else None
        if reason is not None:
            left_out.append({**base, "status": r.info.status, "reason": reason})
            continue
        exp_name = experiments[r.info.experiment_id]
        label = variant_label(exp_name, variant, shared)
        rows.append(_run_row(r, base, exp_name, label, float(scores.max()), missing))
        ended_at = _metric_history(client, r.info.run_id, EPISODE_STEP_METRIC).reindex(scores.index)
        episodes.append(
            pd.DataFrame(
                {
                    "run_id": r.info.run_id,
                    "label": label,
                    "seed": seed,
                    "episode": scores.index.astype(int),
                    "score": scores.to_numpy(),
                    "env_step": ended_at.to_numpy(),  # NaN where a run did not log it
                }
            )
        )
    notes = [f"{len(ids)} run(s) lack {what}" for what, ids in missing.items()]
    runs = _newest_of_each_seed(pd.DataFrame(rows, columns=RUN_COLUMNS), left_out)
    if runs.empty:
        reasons = "; ".join(f"{x['run_name']}: {x['status']}, {x['reason']}" for x in left_out[:10])
        raise ReportError(f"study {study!r} has no finished dqnrepro runs to report: {reasons}")
    return StudyRuns(
        study,
        tracking_uri,
        runs.sort_values(["label", "seed"], ignore_index=True),
        pd.concat([e for e in episodes if e["run_id"].iloc[0] in set(runs["run_id"])], ignore_index=True),
        pd.DataFrame(left_out, columns=["run_id", "run_name", "variant", "seed", "status", "reason"]),
        notes,
        " ".join(sorted(shared)),
    )


def _study_runs(
    client: MlflowClient, experiments: dict[str, str], study: str | None, experiment: str | None
) -> tuple[str, list[Run]]:
    """The study's name and its agents' runs (a sweep's parent run is no agent); none found lists the
    studies there are."""
    if study is None:  # every launch of the experiment: one study, its settings as the variants
        assert experiment is not None, "a whole experiment's runs are read by its name"
        study = experiment
        found = [
            r
            for r in _search(client, list(experiments), "")
            if "study" in r.data.tags and r.data.tags.get("sweep") != "parent"
        ]
    else:
        found = [
            r
            for r in _search(client, list(experiments), tag_filter("study", study))
            if r.data.tags.get("study") == study and r.data.tags.get("sweep") != "parent"
        ]
    if not found:
        known = list_studies(client, experiment)
        listing = ", ".join(known["study"].head(15)) or "none"
        where = f"experiment {experiment!r}" if experiment else "the store"
        raise ReportError(f"no runs of study {study!r} in {where}; studies there (newest first): {listing}")
    return study, found


def _shared_overrides(found: list[Run]) -> frozenset[str]:
    """The overrides every variant of the study has (none where there is one variant)."""
    variants = {r.data.tags.get("variant", "default") for r in found}
    if len(variants) < 2:
        return frozenset()
    return frozenset.intersection(*(frozenset(_overrides(v)) for v in variants))


def _unusable(run: Run, include_smoke: bool) -> str | None:
    """Why a run is no result, from its status and tags alone (None: it may be one)."""
    if run.info.status != "FINISHED":
        return run.data.tags.get("status_reason", "") or "did not finish"
    if run.data.tags.get("smoke") == "true" and not include_smoke:
        return "a smoke=true check, never a result (--smoke reports it)"
    return None


def _run_row(
    r: Run, base: dict, experiment: str, label: str, best_score: float, missing: dict[str, list[str]]
) -> dict:
    """A usable run's row of ``RUN_COLUMNS``. A run from an older dqnrepro may lack a summary metric:
    the nearest thing it logged stands in, and ``missing`` records which runs lacked what."""
    metrics, params = r.data.metrics, r.data.params
    final_eval = metrics.get("summary/final_eval_mean", metrics.get("eval/return_mean"))
    if final_eval is None:
        missing.setdefault("a final greedy evaluation (summary/final_eval_mean)", []).append(r.info.run_id)
    wall = metrics.get("summary/wall_time_s")
    if wall is None and r.info.end_time:
        wall = (r.info.end_time - r.info.start_time) / 1000
        missing.setdefault("summary/wall_time_s (the run's start and end times used)", []).append(
            r.info.run_id
        )
    env_steps = metrics.get("summary/env_steps")
    if env_steps is None:
        env_steps = metrics.get("episode/env_step")  # the env step at which its last episode ended
    sps = metrics.get("summary/env_steps_per_s")
    if sps is None and env_steps and wall:
        sps = env_steps / wall
    success_score = _number(params.get("env.success_score"))
    if np.isnan(success_score):
        missing.setdefault("the param env.success_score (the scores' maximum used)", []).append(r.info.run_id)
        success_score = best_score
    return {
        **base,
        "experiment": experiment,
        "label": label,
        "success_score": success_score,
        "solved_score": _number(params.get("env.solved_score")),
        "final_eval": float("nan") if final_eval is None else final_eval,
        "wall_time_s": float("nan") if wall is None else wall,
        "env_steps": float("nan") if env_steps is None else env_steps,
        "env_steps_per_s": float("nan") if sps is None else sps,
        **{name: float(metrics.get(f"summary/{name}", float("nan"))) for name in COST_METRICS},
        "start_time": r.info.start_time,
    }


def _newest_of_each_seed(runs: pd.DataFrame, left_out: list[dict]) -> pd.DataFrame:
    """A study launched twice has two runs of the same variant and seed: the newest counts, the older
    is listed in ``left_out``."""
    older = runs.duplicated(["label", "seed"], keep="last")
    for r in runs[older].itertuples():
        left_out.append(
            {
                "run_id": r.run_id,
                "run_name": r.run_name,
                "variant": r.variant,
                "seed": r.seed,
                "status": "FINISHED",
                "reason": "superseded by a newer run of the same variant and seed",
            }
        )
    return runs[~older]
