"""The study's figures (seaborn on matplotlib's Agg backend). Each function returns its Figure.

``per_run`` has one row per run (label, seed, success_rate, mean_score, final_eval, ...);
``episodes`` is long form (label, seed, episode, score). A "round" is the seed paper's word for one
independent run, i.e. one seed. Every variant gets the same colour in every figure.
"""

from __future__ import annotations

import textwrap

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from analysis.statistics import MOVING_AVERAGE, moving_average  # noqa: E402

SCORE = "score (episode return)"
sns.set_theme(style="whitegrid", context="notebook")


def wrap(label: str, width: int = 34) -> str:
    return textwrap.fill(label, width)


def palette(labels: list[str]) -> dict[str, tuple[float, float, float]]:
    colours = sns.color_palette("colorblind", max(len(labels), 1))
    return dict(zip(labels, colours, strict=False))


def _per_variant_bars(per_run: pd.DataFrame, column: str, ylabel: str, title: str, colours: dict) -> Figure:
    """One panel per variant, one bar per round (seed)."""
    labels = list(colours)
    fig, axes = plt.subplots(
        1, len(labels), figsize=(max(5.0, 4.2 * len(labels)), 3.8), squeeze=False, sharey=True
    )
    for ax, label in zip(axes[0], labels, strict=True):
        d = per_run[per_run["label"] == label].sort_values("seed")
        ax.bar(d["seed"].astype(str), d[column], color=colours[label], edgecolor="black", linewidth=0.5)
        mean = d[column].mean()
        ax.axhline(mean, color="black", linestyle="--", linewidth=1)
        ax.annotate(f"mean {mean:.1f}", (0.02, 0.93), xycoords="axes fraction", fontsize=9)
        ax.set_title(wrap(label), fontsize=9)
        ax.set_xlabel("round (seed)")
    axes[0][0].set_ylabel(ylabel)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def success_rate_bars(per_run: pd.DataFrame, colours: dict) -> Figure:
    d = per_run.assign(success_pct=100 * per_run["success_rate"])
    return _per_variant_bars(
        d, "success_pct", "episodes at the max score (%)", "Success rate per round", colours
    )


def mean_score_bars(per_run: pd.DataFrame, colours: dict) -> Figure:
    return _per_variant_bars(per_run, "mean_score", f"mean {SCORE}", "Average score per round", colours)


def score_boxplots(episodes: pd.DataFrame, colours: dict) -> Figure:
    """Scores of every episode of each round."""
    labels = list(colours)
    fig, axes = plt.subplots(
        1, len(labels), figsize=(max(5.0, 4.2 * len(labels)), 3.8), squeeze=False, sharey=True
    )
    for ax, label in zip(axes[0], labels, strict=True):
        d = episodes[episodes["label"] == label]
        sns.boxplot(data=d, x="seed", y="score", color=colours[label], ax=ax, fliersize=1.5, linewidth=0.8)
        ax.set_title(wrap(label), fontsize=9)
        ax.set_xlabel("round (seed)")
        ax.set_ylabel(SCORE)
    fig.suptitle("Scores per round (every training episode)")
    fig.tight_layout()
    return fig


def score_distribution(episodes: pd.DataFrame, colours: dict) -> Figure:
    """Histogram and density of every episode's score, all rounds pooled, per variant."""
    fig, ax = plt.subplots(figsize=(8, 4))
    sns.histplot(
        data=episodes,
        x="score",
        hue="label",
        hue_order=list(colours),
        palette=colours,
        stat="density",
        common_norm=False,
        kde=True,
        bins=50,
        element="step",
        alpha=0.25,
        kde_kws={"cut": 0},  # no density beyond the scores that can occur
        ax=ax,
    )
    legend = ax.get_legend()
    if legend is not None:
        legend.set_title("variant")
    ax.set_xlabel(SCORE)
    ax.set_ylabel("density")
    ax.set_title("Distribution of training-episode scores, all rounds")
    fig.tight_layout()
    return fig


def round_learning_curves(episodes: pd.DataFrame, label: str, colour) -> Figure:
    """One panel per round: each episode's score and its 100-episode moving average."""
    d = episodes[episodes["label"] == label]
    seeds = sorted(d["seed"].unique())
    cols = min(5, len(seeds))
    rows = int(np.ceil(len(seeds) / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False, sharex=True, sharey=True
    )
    for ax in axes.flat[len(seeds) :]:
        ax.set_visible(False)
    for ax, seed in zip(axes.flat, seeds, strict=False):
        s = d[d["seed"] == seed].sort_values("episode")
        ax.plot(s["episode"], s["score"], color=colour, alpha=0.3, linewidth=0.6, label="score")
        ax.plot(
            s["episode"],
            moving_average(s["score"].to_numpy()),
            color="black",
            linewidth=1.2,
            label=f"{MOVING_AVERAGE}-episode average",
        )
        ax.set_title(f"round (seed) {seed}", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("episode")
    for ax in axes[:, 0]:
        ax.set_ylabel("score")
    axes.flat[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Learning curve of each round: {wrap(label, 80)}")
    fig.tight_layout()
    return fig


def mean_learning_curves(bands: dict[str, pd.DataFrame], colours: dict, x: str = "episode") -> Figure:
    """Mean over rounds of the 100-episode moving average, with its 95% bootstrap band, against
    ``x``: the band's "episode" or "env_step" column."""
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for label, band in bands.items():
        ax.plot(band[x], band["mean"], color=colours[label], label=wrap(label, 50))
        ax.fill_between(band[x], band["low"], band["high"], color=colours[label], alpha=0.25)
    ax.set_xlabel(x.replace("_", " "))
    ax.set_ylabel(f"{MOVING_AVERAGE}-episode average score")
    ax.set_title("Mean learning curve across rounds (95% bootstrap CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def aggregate_intervals(
    estimates: pd.DataFrame, colours: dict, what: str, score_range: tuple[float, float]
) -> Figure:
    """IQM, mean and median with 95% CIs, one row per variant (rliable's interval plot)."""
    metrics = list(dict.fromkeys(estimates["metric"]))
    labels = list(colours)
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(3.6 * len(metrics), 0.6 * len(labels) + 1.6), sharey=True
    )
    for ax, metric in zip(np.atleast_1d(axes), metrics, strict=True):
        for y, label in enumerate(labels):
            row = estimates[(estimates["metric"] == metric) & (estimates["label"] == label)]
            if row.empty:
                continue
            est, low, high = row[["estimate", "low", "high"]].to_numpy()[0]
            ax.barh(y, high - low, left=low, height=0.6, color=colours[label], alpha=0.7)
            ax.plot([est, est], [y - 0.3, y + 0.3], color="black", linewidth=2)
        ax.set_yticks(range(len(labels)), [wrap(lbl, 28) for lbl in labels], fontsize=8)
        ax.set_title(metric)
        ax.set_xlabel(what)
        low, high = score_range  # the whole score range: an interval's width reads the same in every panel
        ax.set_xlim(low - 0.02 * (high - low), high + 0.02 * (high - low))
    fig.suptitle(f"{what}: point estimate and 95% bootstrap CI")
    fig.tight_layout()
    return fig


def performance_profiles(profiles: dict[str, pd.DataFrame], colours: dict, what: str) -> Figure:
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, p in profiles.items():
        ax.plot(p["tau"], p["fraction"], color=colours[label], label=wrap(label, 50), drawstyle="steps-post")
        ax.fill_between(p["tau"], p["low"], p["high"], color=colours[label], alpha=0.2, step="post")
    ax.set_xlabel(f"{what} threshold tau")
    ax.set_ylabel("fraction of runs with score >= tau")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("Performance profile (95% bootstrap band)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def improvement_heatmap(table: pd.DataFrame, labels: list[str]) -> Figure:
    """P(row variant > column variant) on the final score."""
    grid = table.pivot(index="X", columns="Y", values="P(X > Y)").reindex(index=labels, columns=labels)
    grid.index, grid.columns = [wrap(x, 28) for x in labels], [wrap(x, 16) for x in labels]
    fig, ax = plt.subplots(figsize=(1.6 * len(labels) + 3, 1.0 * len(labels) + 2))
    sns.heatmap(
        grid, annot=True, fmt=".2f", vmin=0, vmax=1, cmap="vlag", cbar_kws={"label": "P(X > Y)"}, ax=ax
    )
    ax.set_xlabel("Y")
    ax.set_ylabel("X")
    ax.set_title("Probability of improvement P(X > Y), final score")
    fig.tight_layout()
    return fig
