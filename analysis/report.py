"""Build ``reports/<study>/``: figures, CSV tables and one page (report.md and report.html).

    python -m analysis.report                          # every study in ./mlflow.db
    python -m analysis.report --study paper10 --experiment cartpole_paper
    python -m analysis.report --newest --store http://127.0.0.1:5000

Reads MLflow through its API only. Runs that are RUNNING, FAILED or KILLED, or that lack the
per-episode metric, are listed in the report and left out of every number.
"""

from __future__ import annotations

import argparse
import hashlib
import html
import os
import re
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from xml.etree import ElementTree

import markdown
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from markdown.treeprocessors import Treeprocessor
from matplotlib.figure import Figure

from analysis import figures
from analysis.replication import PAPER_EXPERIMENT, replication_table
from analysis.runs import (
    ReportError,
    StudyRuns,
    list_studies,
    load_study,
    open_store,
    short_labels,
)
from analysis.statistics import (
    CONFIDENCE,
    RANDOM_STATE,
    REPS_CURVE,
    REPS_POINT,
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
from dqnrepro.uris import without_credentials

FINAL = "final greedy evaluation score"


def default_store() -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{Path.cwd() / 'mlflow.db'}"


def _slug(text: str) -> str:
    """A file or folder name from any text: never a path, never '.' or '..', and distinct for distinct
    texts (``my study`` and ``my_study`` are two studies: a text the name does not spell exactly gets a
    hash of itself)."""
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_.")[:80] or "variant"
    if slug == text and not HASHED.fullmatch(text):
        return slug
    return f"{slug}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


HASHED = re.compile(r".*-[0-9a-f]{8}")  # what a hashed name looks like: a text that does is hashed too


def md_text(text: object) -> str:
    """Text from the store (study, run and variant names, reasons, tags) as inert Markdown: no link, image,
    HTML or autolink can form from it, and a table's cell stays one cell."""
    out = str(text).replace("\\", "\\\\")
    for char, escaped in (("[", "\\["), ("]", "\\]"), ("|", "\\|"), ("`", "\\`"), ("*", "\\*")):
        out = out.replace(char, escaped)
    return out.replace("<", "&lt;").replace(">", "&gt;").replace("\n", " ")


def md_code(text: object) -> str:
    """Text from the store as a code span (``x``), which nothing in the text can close."""
    text = str(text).replace("\n", " ")
    fence = "`" * (max((len(run) for run in re.findall(r"`+", text)), default=0) + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"


def check_study_name(study: str) -> None:
    """A study becomes a folder under --out: refuse what would be a path (training refuses it too)."""
    if not study or study in (".", "..") or any(c in study for c in "/\\") or any(ord(c) < 32 for c in study):
        raise ReportError(
            f"--study ({study!r}) must be a study name, not a path: no '/', '\\' or control characters, "
            "and not '.' or '..'"
        )


class OwnFilesOnly(Treeprocessor):
    """No live link or image but the report's own files: any other ``<a>`` or ``<img>`` (whatever text
    from the store made it) becomes plain text."""

    def __init__(self, md: markdown.Markdown, own: set[str]) -> None:
        super().__init__(md)
        self.own = own

    def run(self, root: ElementTree.Element) -> None:
        for element in root.iter():
            if element.tag == "a" or (element.tag == "img" and element.get("src") not in self.own):
                text = element.get("alt") if element.tag == "img" else None
                element.tag = "span"
                element.attrib.clear()
                if text is not None:
                    element.text = text


def to_html(page: str, own: set[str] | None = None) -> str:
    """The page's Markdown as HTML with any raw HTML in it (from run names, tags, study names: text
    that came from the store) shown as text, never interpreted, and images only of ``own`` files."""
    md = markdown.Markdown(extensions=["tables"])
    md.preprocessors.deregister("html_block")
    md.inlinePatterns.deregister("html")
    md.treeprocessors.register(OwnFilesOnly(md, own or set()), "own_files_only", 0)
    return md.convert(page)


MIN_CI_ROUNDS = 3  # a bootstrap over fewer rounds is their min and max, not an interval


def _ci(estimate: float, low: float, high: float, fmt: str = "{:.1f}", n: int | None = None) -> str:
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
                "success rate % [95% CI]": _ci(
                    100 * rate.mean(), 100 * float(rate_ci[0]), 100 * float(rate_ci[1]), n=rate.size
                ),
                "mean score [95% CI]": _ci(
                    mean_score.mean(), float(score_ci[0]), float(score_ci[1]), n=mean_score.size
                ),
                "median first max-score episode": (
                    f"{median_first:.0f} ({reached}/{len(d)} reached)"
                    if np.isfinite(median_first)
                    else f"not reached by half ({reached}/{len(d)} reached)"
                ),
                "last-100 mean": f"{d['last100_mean'].mean():.1f}",
                "learning-curve area per env step [95% CI]": (
                    _ci(float(area.mean()), float(area_ci[0]), float(area_ci[1]), n=area.size)
                    if area.size
                    else "n/a"
                ),
                "env steps to a 100-episode mean >= threshold (median)": (
                    f"{median_to_solved:.0f} ({solved_runs}/{len(d)} reached)"
                    if np.isfinite(median_to_solved)
                    else f"not reached by half ({solved_runs}/{len(d)} reached)"
                ),
                "final eval IQM [95% CI]": (
                    _ci(float(iqm(final)), float(final_ci[0]), float(final_ci[1]), n=final.size)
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


def _save(fig: Figure, folder: Path, name: str) -> str:
    fig.savefig(folder / name, dpi=110)
    plt.close(fig)
    return name


def figures_of(study: Study) -> dict[str, tuple[Figure, str]]:
    """Every figure of the study and its file name, by key; variants named by their short names
    (``Study.names``) in legends and panels."""
    names = study.names

    def short(df: pd.DataFrame, *columns: str) -> pd.DataFrame:
        return df.assign(**{c: df[c].map(names) for c in columns})

    def by_name(curves: dict[str, pd.DataFrame]) -> dict[str, pd.DataFrame]:
        return {names[label]: curve for label, curve in curves.items()}

    colours = figures.palette([names[label] for label in study.labels])
    per_run, episodes = short(study.per_run, "label"), short(study.data.episodes, "label")
    counts = {str(k): int(v) for k, v in per_run.groupby("label")["seed"].nunique().items()}  # each one's n
    drawn = {
        "success": (figures.success_rate_bars(per_run, colours), "success_rate_per_round.png"),
        "mean_score": (figures.mean_score_bars(per_run, colours), "mean_score_per_round.png"),
        "boxplot": (figures.score_boxplots(episodes, colours), "score_boxplot_per_round.png"),
        "distribution": (figures.score_distribution(episodes, colours), "score_distribution.png"),
        "mean_curve": (
            figures.mean_learning_curves(by_name(study.bands), colours, counts=counts),
            "mean_learning_curve.png",
        ),
    }
    step_bands = {name: band for name, band in by_name(study.step_bands).items() if not band.empty}
    if step_bands:
        drawn["step_curve"] = (
            figures.mean_learning_curves(step_bands, colours, x="env_step", counts=counts),
            "mean_learning_curve_by_env_step.png",
        )
    for label in study.labels:
        drawn[f"curves:{label}"] = (
            figures.round_learning_curves(study.data.episodes, label, colours[names[label]]),
            f"learning_curves_{_slug(label)}.png",
        )
    if not study.estimates.empty:
        drawn["aggregates"] = (
            figures.aggregate_intervals(
                short(study.estimates, "label"), colours, FINAL, score_range(study.per_run), counts
            ),
            "final_score_aggregates.png",
        )
        drawn["profile"] = (
            figures.performance_profiles(by_name(study.profiles), colours, FINAL, counts),
            "performance_profile.png",
        )
    if not study.improvement.empty:
        drawn["improvement"] = (
            figures.improvement_heatmap(
                short(study.improvement, "X", "Y"), [names[label] for label in study.profiles], counts
            ),
            "probability_of_improvement.png",
        )
    return drawn


def draw(study: Study, folder: Path) -> dict[str, str]:
    """Every figure saved into ``folder``: key -> file name."""
    return {key: _save(fig, folder, name) for key, (fig, name) in figures_of(study).items()}


def _md_table(df: pd.DataFrame) -> str:
    """A table whose text cells (from the store) are inert Markdown."""
    text = df.select_dtypes(include=["object", "string"]).columns
    shown = df.assign(**{c: df[c].map(lambda v: v if pd.isna(v) else md_text(v)) for c in text})
    return shown.rename(columns=md_text).to_markdown(index=False, floatfmt=".3g")


VERDICT_COLUMNS = (
    "variant",
    "seeds",
    "solved (eval >= threshold) [95% Wilson CI]",
    "final eval IQM [95% CI]",
    "time to solve, env steps: median [IQR]",
)
MAIN_COLUMNS = (
    "variant",
    "seeds",
    "episodes (median)",
    "env steps (median)",
    "success rate % [95% CI]",
    "mean score [95% CI]",
    "last-100 mean",
    "final eval mean",
)


def page_tables(table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """The summary as the page shows it: the verdict first, then the paper's measures, then the rest (a
    table of 20+ columns runs past the page)."""
    verdict = table[[c for c in VERDICT_COLUMNS if c in table]]
    main = table[[c for c in MAIN_COLUMNS if c in table]]
    shown = set(VERDICT_COLUMNS) | set(MAIN_COLUMNS)
    more = table[["variant", *[c for c in table if c not in shown]]]
    return verdict, main, more


def write_page(study: Study, drawn: dict[str, str], folder: Path, build_s: float) -> str:
    d = study.data
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"# Study {md_code(d.study)}",
        "",
        f"{len(d.runs)} finished run(s) in {len(study.labels)} variant(s), read from "
        f"{md_code(d.tracking_uri)} on {now}. A *round* is one independent run (one seed), as in the seed "
        "paper.",
        "",
    ]
    if not d.left_out.empty:
        lines += [
            f"**Left out ({len(d.left_out)} run(s))**: not finished or not usable; none of their data is "
            "in any number below.",
            "",
            _md_table(d.left_out),
            "",
        ]
    if d.shared_overrides:
        shared = md_code(d.shared_overrides)
        lines += [f"Overrides shared by every variant (left out of their names): {shared}", ""]
    lines += [f"Note: {md_text(n)}." for n in d.notes] + ([""] if d.notes else [])
    verdict, main, more = page_tables(study.table)
    lines += [
        "## Verdict",
        "",
        "Each round's final greedy evaluation on fresh episodes against the env's solved score: the seeds "
        f"that solved it (95% Wilson interval), the IQM of their scores (95% bootstrap interval, from "
        f"{MIN_CI_ROUNDS} rounds on), and how long solving took.",
        "",
        _md_table(verdict),
        "",
        "## Summary per variant",
        "",
        "Success rate is the seed paper's: the share of a round's *training* episodes (exploring) that "
        "reached the max score; the verdict above is the greedy evaluation's.",
        "",
        _md_table(main),
        "",
        "More per variant (all of it in summary.csv):",
        "",
        _md_table(more),
        "",
    ]
    if study.replication is not None:
        rep = study.replication
        lines += [
            "## Replication of the seed paper",
            "",
            '"Reviving DeepMind\'s DQN: A Replication Study" (DQN on CartPole-v1, 10 rounds x 1000 '
            f"episodes). Column {md_code(study.paper_label)} is the paper's algorithm as its code ran; "
            "the verdict applies the test in the next column to it. The other columns measure the same "
            "thing for the study's other variants (the corrected and tuned presets when `make study` ran "
            "them). Budgets differ (the paper's preset trains 1000 episodes, the others a fixed number of "
            "env steps; see the summary table), so compare training-episode rates with that in mind; the "
            "final greedy evaluation below is the like-for-like comparison.",
            "",
            _md_table(rep),
            "",
        ]
    lines += [
        "## The paper's figures",
        "",
        f"![Success rate per round: training episodes at the max score]({drawn['success']})",
        "",
        "Success rate (the paper's): the share of each round's *training* episodes that reached the maximum "
        "score (CartPole: 500); the dashed line is the mean over rounds. Training explores, so this is not "
        "the greedy evaluation of the verdict.",
        "",
        f"![Average score per round]({drawn['mean_score']})",
        "",
        f"![Score box plot per round]({drawn['boxplot']})",
        "",
        f"![Score distribution]({drawn['distribution']})",
        "",
    ]
    for label in study.labels:
        lines += [f"![Learning curves of {md_text(label)}]({drawn[f'curves:{label}']})", ""]
    with_video = [label for label in study.labels if f"video:{label}" in drawn]
    if with_video:
        lines += [
            "## The learned policies",
            "",
            "The first greedy evaluation episode of each variant's median seed (by final eval), recorded "
            "with `eval.video=true`.",
            "",
        ]
        for label in with_video:
            lines += [
                f"![{md_text(label)}]({drawn[f'video:{label}']})",
                "",
                f"{md_code(label)}: {drawn[f'video_seed:{label}']}",
                "",
            ]
    lines += [
        "## Statistics that hold up",
        "",
        f"![Mean learning curve]({drawn['mean_curve']})",
        "",
        "Mean over rounds of each round's 100-episode moving average, over the episodes every round of "
        f"the variant has, with a {CONFIDENCE:.0%} percentile-bootstrap band across rounds.",
        "",
    ]
    if "step_curve" in drawn:
        lines += [
            f"![Mean learning curve by env step]({drawn['step_curve']})",
            "",
            "The same average against env steps (sample efficiency, as RL papers compare it): at env step "
            "t, each round's average of the episodes that ended by t; drawn up to the shortest round's "
            "env steps.",
            "",
        ]
    if any(name != label for label, name in study.names.items()):
        legend = pd.DataFrame({"in the figures": list(study.names.values()), "variant": list(study.names)})
        lines += ["Figure legends use short names:", "", _md_table(legend), ""]
    if "aggregates" in drawn:
        est = study.estimates.assign(
            value=[_ci(e, lo, hi) for e, lo, hi in study.estimates[["estimate", "low", "high"]].to_numpy()]
        ).pivot(index="label", columns="metric", values="value")
        est = est.reindex(
            index=[x for x in study.labels if x in est.index], columns=["IQM", "mean", "median"]
        )
        lines += [
            f"![Aggregates of the final score]({drawn['aggregates']})",
            "",
            f"Final score = the {FINAL} of each run (its greedy policy after training).",
            "",
            _md_table(est.reset_index().rename(columns={"label": "variant"})),
            "",
            f"![Performance profile]({drawn['profile']})",
            "",
        ]
    if "improvement" in drawn:
        imp = study.improvement.assign(
            **{
                "P(X > Y) [95% CI]": [
                    _ci(p, lo, hi, "{:.2f}")
                    for p, lo, hi in study.improvement[["P(X > Y)", "low", "high"]].to_numpy()
                ]
            }
        )[["X", "Y", "P(X > Y) [95% CI]"]]
        lines += [f"![Probability of improvement]({drawn['improvement']})", "", _md_table(imp), ""]
    lines += [
        "## Definitions",
        "",
        "- Success rate: share of a round's training episodes whose score reached the environment's "
        "maximum (`env.success_score`); mean over rounds, with its bootstrap CI.",
        "- First max-score episode: 0-based index of a round's first such episode; the median counts a "
        "round that never got there as later than any.",
        "- IQM: mean of the middle 50% of runs; probability of improvement: Mann-Whitney U / (n_x n_y), "
        "ties 1/2; performance profile: share of runs scoring >= tau (Agarwal et al. 2021, rliable's "
        "definitions).",
        f"- Intervals: {CONFIDENCE:.0%} percentile bootstrap over runs (scipy.stats.bootstrap; "
        f"{REPS_POINT:,} resamples for point metrics and P(X > Y), {REPS_CURVE:,} for profiles and "
        f"curves), random state {RANDOM_STATE}: the same runs give the same report.",
        "",
        f"Built in {build_s:.1f} s by `python -m analysis.report`. Tables as CSV beside this page.",
    ]
    return "\n".join(lines) + "\n"


HTML = """<!doctype html>
<html><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em; }}
table {{ border-collapse: collapse; font-size: 0.85em; margin: 1em 0; }}
th, td {{ border: 1px solid #ccc; padding: 4px 8px; text-align: left; vertical-align: top; }}
th {{ background: #f3f3f3; }}
img {{ max-width: 100%; }}
code {{ background: #f3f3f3; padding: 0 3px; }}
</style></head><body>
{body}
</body></html>
"""


VIDEO = "eval_video.gif"  # what eval.video logs to each run


def median_run(runs: pd.DataFrame) -> pd.Series:
    """The run whose final eval is the median of its variant's (the lower of the middle two)."""
    ranked = runs.dropna(subset=["final_eval"]).sort_values(["final_eval", "seed"], ignore_index=True)
    return ranked.iloc[(len(ranked) - 1) // 2]


def fetch_videos(client, study: Study, folder: Path) -> dict[str, str]:
    """Each variant's median-seed video (eval.video), copied beside the page: ``video:<label>`` -> file.
    Variants trained without eval.video have none."""
    videos = {}
    for label in study.labels:
        runs = study.per_run[study.per_run["label"] == label]
        if runs["final_eval"].notna().sum() == 0:
            continue
        run = median_run(runs)
        if VIDEO not in {a.path for a in client.list_artifacts(run["run_id"])}:
            continue
        name = f"video_{_slug(label)}.gif"
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copyfile(client.download_artifacts(run["run_id"], VIDEO, tmp), folder / name)
        videos[f"video:{label}"] = name
        videos[f"video_seed:{label}"] = f"seed {run['seed']}, final eval {run['final_eval']:.1f}"
    return videos


def build_report(
    client, tracking_uri: str, study: str | None, experiment: str | None, out: Path, smoke: bool = False
) -> Path:
    """Write reports/<study>/ (``study`` None: every launch of ``experiment`` as one study, in
    reports/<experiment>/) and return the folder."""
    start = time.perf_counter()
    data = load_study(client, study, experiment, without_credentials(tracking_uri), include_smoke=smoke)
    study = data.study
    s = analyse(data)
    folder = out / _slug(study)
    folder.mkdir(parents=True, exist_ok=True)
    drawn = draw(s, folder)
    drawn.update(fetch_videos(client, s, folder))
    s.per_run.drop(columns=["start_time"]).to_csv(folder / "per_run.csv", index=False)
    s.table.to_csv(folder / "summary.csv", index=False)
    if not s.estimates.empty:
        s.estimates.to_csv(folder / "final_score_aggregates.csv", index=False)
    if not s.improvement.empty:
        s.improvement.to_csv(folder / "probability_of_improvement.csv", index=False)
    if s.replication is not None:
        s.replication.to_csv(folder / "replication.csv", index=False)
    if not data.left_out.empty:
        data.left_out.to_csv(folder / "left_out.csv", index=False)
    page = write_page(s, drawn, folder, time.perf_counter() - start)
    (folder / "report.md").write_text(page)
    title = html.escape(f"dqnrepro study {study}")
    (folder / "report.html").write_text(HTML.format(title=title, body=to_html(page, set(drawn.values()))))
    print(f"study {study!r}: {len(data.runs)} run(s), {len(s.labels)} variant(s) -> {folder / 'report.html'}")
    if not data.left_out.empty:
        for r in data.left_out.itertuples():
            print(f"  left out {r.run_name} ({r.status}): {r.reason}")
    for note in data.notes:
        print(f"  note: {note}")
    print(console_table(page_tables(s.table)[0]))
    print(f"  (every column: {folder / 'summary.csv'})")
    if s.replication is not None:
        print(console_table(s.replication[["claim", s.paper_label, "verdict"]]))
    return folder


CONSOLE_COLUMNS = 100


def console_table(table: pd.DataFrame) -> str:
    """A table for the terminal, at most ``CONSOLE_COLUMNS`` wide: one block per row (named by its first
    column) when a row would run past it."""
    text = table.to_string(index=False)
    if max(len(line) for line in text.splitlines()) <= CONSOLE_COLUMNS:
        return text
    first, blocks = table.columns[0], []
    for row in table.to_dict("records"):
        blocks += [f"  {row[first]}"] + [f"    {k}: {v}" for k, v in row.items() if k != first]
    return "\n".join(line[:CONSOLE_COLUMNS] for line in blocks)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--store", default=None, help="MLflow tracking URI (default: MLFLOW_TRACKING_URI or ./mlflow.db)"
    )
    parser.add_argument("--study", default=None, help="the study (tag) to report; default: every study")
    parser.add_argument("--experiment", default=None, help="only runs of this MLflow experiment")
    parser.add_argument("--newest", action="store_true", help="only the newest study")
    parser.add_argument("--out", type=Path, default=Path("reports"))
    parser.add_argument(
        "--by",
        choices=("experiment", "launch"),
        default="experiment",
        help="without --study: one report per experiment (every launch of a preset, its settings as "
        "variants; the default) or one per launch (its study tag)",
    )
    parser.add_argument(
        "--smoke", action="store_true", help="report smoke=true runs too (left out by default)"
    )
    args = parser.parse_args(argv)
    uri = args.store or default_store()
    try:
        if args.study:
            check_study_name(args.study)
        client = open_store(uri)
        if args.study:
            studies = [args.study]
        else:
            known = list_studies(client, args.experiment)
            if known.empty:
                where = f"experiment {args.experiment!r}" if args.experiment else uri
                raise ReportError(f"no dqnrepro runs in {where}: train first (make train, make study)")
            if not args.smoke:  # a study of smoke=true checks alone is no result
                known = known[~known["smoke"].astype(bool)]
            if known.empty:
                raise ReportError(
                    "only smoke=true runs in the store (checks, not results): --smoke reports them"
                )
            studies = list(known["study"].head(1) if args.newest else known["study"])
            if args.by == "experiment" and not args.newest:  # one report per experiment, its launches in it
                studies = list(dict.fromkeys(e for names in known["experiments"] for e in names.split(", ")))
    except ReportError as err:
        print(f"report: {err}", file=sys.stderr)
        return 2
    failed = 0
    whole = not args.study and args.by == "experiment" and not args.newest
    for study in studies:  # one study's failure, whatever it is, does not stop the others
        try:
            if whole:  # ``study`` names an experiment here
                build_report(client, uri, None, study, args.out, smoke=args.smoke)
            else:
                build_report(client, uri, study, args.experiment, args.out, smoke=args.smoke)
        except ReportError as err:
            print(f"report: {err}", file=sys.stderr)
            failed += 1
        except Exception as err:
            print(f"report: study {study!r} failed ({type(err).__name__}: {str(err)[:300]})", file=sys.stderr)
            failed += 1
    return 2 if failed == len(studies) else (1 if failed else 0)


if __name__ == "__main__":
    from dqnrepro.uris import credentials_to_environment  # a store's password off the command line

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)
    sys.exit(main())
