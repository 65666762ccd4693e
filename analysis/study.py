"""A study's numbers, computed once from its runs: what the report's page, figures and tables show.

Study                    everything the page shows (per-run table, summary per variant, curves,
                         final-score estimates, profiles, P(X > Y), the replication table)
analyse(data)            a ``runs.StudyRuns`` -> ``Study``
per_run_table(data)      one row per run: the paper's per-round figures
variant_table(...)       the summary per variant, its cells as the page shows them
time_to_solve_columns(d) time to solve over the solved seeds, and the cost of a solved seed
score_range(per_run)     the final scores' axis
ci_text(...)             an estimate and its interval as text; MIN_CI_ROUNDS
FINAL                    what a run's final score is
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.replication import PAPER_EXPERIMENT, replication_table
from analysis.runs import StudyRuns, short_labels
from analysis.statistics import (
    aggregate_estimates,
    bootstrap_ci,
    env_step_curve_band,
    improvement_table,
    iqm,
    learning_curve_band,
    mean,
    median_first_success,
    moving_average,
    performance_profile,
    run_summary,
    wilson_interval,
)

FINAL = "final greedy evaluation score"  # what a run's final score is, in figures and on the page

MIN_CI_ROUNDS = 3  # a bootstrap over fewer rounds is their min and max, not an interval


def ci_text(estimate: float, low: float, high: float, fmt: str = "{:.1f}", n: int | None = None) -> str:
    """``estimate [low, high]``; the estimate alone where there is no interval, and ``[n too small]``
    under ``MIN_CI_ROUNDS`` rounds."""
    if np.isnan(estimate):
        return "n/a"
    if n is not None and n < MIN_CI_ROUNDS:
        return f"{fmt.format(estimate)} [n too small]"
    if np.isnan(low):
        return fmt.format(estimate)
    return f"{fmt.format(estimate)} [{fmt.format(low)}, {fmt.format(high)}]"


def _seconds(value: float) -> str:
    return "n/a" if np.isnan(value) else f"{value:.0f}" if value >= 10 else f"{value:.2g}"


@dataclass
class Study:
    """Everything the page shows, computed once."""

    data: StudyRuns
    per_run: pd.DataFrame
    labels: list[str]
    table: pd.DataFrame
    estimates: pd.DataFrame
    profiles: dict[str, pd.DataFrame]
    improvement: pd.DataFrame
    bands: dict[str, pd.DataFrame]
    step_bands: dict[str, pd.DataFrame]  # the same curves by env step (empty where not logged)
    names: dict[str, str]  # label -> its short name in figure legends
    replication: pd.DataFrame | None
    paper_label: str | None


def per_run_table(data: StudyRuns) -> pd.DataFrame:
    """One row per run: the paper's per-round figures computed from its episode scores."""
    grouped = dict(tuple(data.episodes.groupby("run_id")))
    rows = []
    for run in data.runs.itertuples(index=False):
        episodes = grouped[run.run_id].sort_values("episode")
        summary = run_summary(
            episodes["score"].to_numpy(),
            run.success_score,
            episodes["env_step"].to_numpy(),
            run.solved_score,
            run.env_steps,
        )
        rows.append({**run._asdict(), **summary})
    return pd.DataFrame(rows)


def _solved(runs: pd.DataFrame) -> str:
    """``k/n [low, high]%``: the runs whose final eval reached the env's threshold, with a Wilson interval."""
    k, n = int((runs["final_eval"] >= runs["solved_score"]).sum()), len(runs)
    low, high = wilson_interval(k, n)
    return f"{k}/{n} [{100 * low:.0f}, {100 * high:.0f}]%"


def variant_table(per_run: pd.DataFrame, labels: list[str]) -> pd.DataFrame:
    rows = []
    for label in labels:
        d = per_run[per_run["label"] == label]
        rate = d["success_rate"].to_numpy()
        mean_score = d["mean_score"].to_numpy()
        final = d["final_eval"].dropna().to_numpy()
        first = d["first_success_episode"].to_numpy()
        median_first = median_first_success(first)
        reached = int(np.isfinite(first).sum())
        to_solved = d["steps_to_solved_average"].to_numpy()
        median_to_solved, solved_runs = median_first_success(to_solved), int(np.isfinite(to_solved).sum())
        area = d["curve_area"].dropna().to_numpy()
        area_ci = bootstrap_ci((area,), mean) if area.size else (np.nan, np.nan)
        rate_ci = bootstrap_ci((rate,), mean)
        score_ci = bootstrap_ci((mean_score,), mean)
        final_ci = bootstrap_ci((final,), iqm) if final.size else (np.nan, np.nan)
        rows.append(
            {
                "variant": label,
                "seeds": len(d),
                "episodes (median)": f"{d['episodes'].median():.0f}",
                "env steps (median)": f"{d['env_steps'].median():.0f}"
                if d["env_steps"].notna().any()
                else "n/a",
                "success rate % [95% CI]": ci_text(
                    100 * rate.mean(), 100 * float(rate_ci[0]), 100 * float(rate_ci[1]), n=rate.size
                ),
                "mean score [95% CI]": ci_text(
                    mean_score.mean(), float(score_ci[0]), float(score_ci[1]), n=mean_score.size
                ),
                "median first max-score episode": (
                    f"{median_first:.0f} ({reached}/{len(d)} reached)"
                    if np.isfinite(median_first)
                    else f"not reached by half ({reached}/{len(d)} reached)"
                ),
                "last-100 mean": f"{d['last100_mean'].mean():.1f}",
                "learning-curve area per env step [95% CI]": (
                    ci_text(float(area.mean()), float(area_ci[0]), float(area_ci[1]), n=area.size)
                    if area.size
                    else "n/a"
                ),
                "env steps to a 100-episode mean >= threshold (median)": (
                    f"{median_to_solved:.0f} ({solved_runs}/{len(d)} reached)"
                    if np.isfinite(median_to_solved)
                    else f"not reached by half ({solved_runs}/{len(d)} reached)"
                ),
                "final eval IQM [95% CI]": (
                    ci_text(float(iqm(final)), float(final_ci[0]), float(final_ci[1]), n=final.size)
                    if final.size
                    else "n/a"
                ),
                "final eval mean": f"{final.mean():.1f}" if final.size else "n/a",
                "solved (eval >= threshold) [95% Wilson CI]": _solved(d),
                **time_to_solve_columns(d),
                "wall time per run (s, median)": _seconds(d["wall_time_s"].median()),
                "env steps/s (median)": f"{d['env_steps_per_s'].median():.0f}",
            }
        )
    return pd.DataFrame(rows)


def _median_iqr(values: np.ndarray, fmt: str = "{:.0f}") -> str:
    q1, median, q3 = np.percentile(values, [25, 50, 75])
    return f"{fmt.format(median)} [{fmt.format(q1)}, {fmt.format(q3)}]"


def time_to_solve_columns(d: pd.DataFrame) -> dict[str, str]:
    """Time to solve over the variant's solved seeds (median [IQR]; the others counted apart: they never
    solved), and what a solved seed cost: every seed's core seconds over the solved seeds' count."""
    solved = d[(d["final_eval"] >= d["solved_score"]) & d["time_to_solve_env_steps"].notna()]
    never = f"{len(d) - len(solved)}/{len(d)} never solved"
    if solved.empty:
        return {
            "time to solve, env steps: median [IQR]": f"n/a ({never})",
            "time to solve, core s: median [IQR]": "n/a",
            "core s per solved seed": "n/a",
        }
    core = d["core_s"]
    return {
        "time to solve, env steps: median [IQR]": (
            f"{_median_iqr(solved['time_to_solve_env_steps'].to_numpy())} ({never})"
        ),
        "time to solve, core s: median [IQR]": _median_iqr(
            solved["time_to_solve_core_s"].to_numpy(), "{:.1f}"
        ),
        "core s per solved seed": f"{core.sum() / len(solved):.1f}" if core.notna().all() else "n/a",
    }


def score_range(per_run: pd.DataFrame) -> tuple[float, float]:
    """The final scores' axis: from 0 (or the lowest final eval, for envs with negative returns such
    as Acrobot's -500) to the success score (or the highest final eval, if above it)."""
    finals = per_run["final_eval"].dropna()
    low = min(0.0, float(finals.min())) if len(finals) else 0.0
    high = max(float(per_run["success_score"].max()), float(finals.max()) if len(finals) else -np.inf)
    return low, high if high > low else low + 1.0


def analyse(data: StudyRuns) -> Study:
    per_run = per_run_table(data)
    experiments = per_run.groupby("label")["experiment"].first()
    paper = [lbl for lbl, e in experiments.items() if e == PAPER_EXPERIMENT]
    # the paper's preset first, then the others by name: the same order in every figure and table
    labels = paper + sorted(lbl for lbl in experiments.index if lbl not in paper)
    paper_label = paper[0] if paper else None
    estimates, profiles, finals, bands, step_bands = [], {}, {}, {}, {}
    low, top = score_range(per_run)
    taus = np.linspace(low, top, 101)
    for label in labels:
        d = per_run[per_run["label"] == label]
        final = d["final_eval"].dropna().to_numpy()
        if final.size:
            finals[label] = final
            estimates.append(aggregate_estimates(final).assign(label=label))
            profiles[label] = performance_profile(final, taus)
        # learning curves over the episodes every run of the variant has
        runs = data.episodes[data.episodes["label"] == label]
        curves = [g.sort_values("episode")["score"].to_numpy() for _, g in runs.groupby("run_id")]
        common = min(len(c) for c in curves)
        bands[label] = learning_curve_band(np.stack([moving_average(c)[:common] for c in curves]))
        total = d.set_index("run_id")["env_steps"]
        step_bands[label] = env_step_curve_band(
            [
                (g["score"].to_numpy(), g["env_step"].to_numpy(), float(total[run_id]))
                for run_id, g in runs.sort_values("episode").groupby("run_id")
            ]
        )
    return Study(
        data,
        per_run,
        labels,
        variant_table(per_run, labels),
        pd.concat(estimates, ignore_index=True) if estimates else pd.DataFrame(),
        profiles,
        improvement_table(finals) if len(finals) > 1 else pd.DataFrame(),
        bands,
        step_bands,
        short_labels(labels),
        replication_table(per_run, data.episodes, paper_label) if paper_label else None,
        paper_label,
    )
