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
    """``label`` on lines of at most ``width`` characters, broken at spaces only: a setting such as
    ``optimizer.lr=1e-3`` is never cut in two (a word longer than ``width`` keeps its own line)."""
    return textwrap.fill(label, width, break_long_words=False, break_on_hyphens=False)


def n_text(counts: dict[str, int]) -> str:
    """The figure's n: rounds (seeds) per variant, said once if every variant has the same."""
    values = sorted(set(counts.values()))
    if len(values) == 1:
        return f"n = {values[0]} round{'s' if values[0] != 1 else ''}" + (" each" if len(counts) > 1 else "")
    return "n = " + ", ".join(f"{n}" for n in counts.values()) + " rounds"


def with_n(label: str, counts: dict[str, int] | None) -> str:
    return f"{label} (n={counts[label]})" if counts and label in counts else label


def band_drawn(counts: dict[str, int] | None, label: str) -> bool:
    """An interval needs two rounds at least: with one there is none to draw (nor to claim)."""
    return counts is None or counts.get(label, 0) >= 2


def _legend_outside(ax) -> None:
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def palette(labels: list[str]) -> dict[str, tuple[float, float, float]]:
    colours = sns.color_palette("colorblind", max(len(labels), 1))
    return dict(zip(labels, colours, strict=False))


def _per_variant_bars(
    per_run: pd.DataFrame, column: str, ylabel: str, title: str, colours: dict, limits: tuple | None = None
) -> Figure:
    """One panel per variant, one bar per round (seed); the mean a dashed line, said in the panel's title
    (a label beside the line would be struck through where the bars reach it)."""
    labels = list(colours)
    fig, axes = plt.subplots(
        1,
        len(labels),
        figsize=(max(5.0, 4.2 * len(labels)), 4.0),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    values = per_run[column].to_numpy(dtype=float)
    finite = values[np.isfinite(values)]
    low = min(0.0, float(finite.min())) if finite.size else 0.0
    high = max(float(finite.max()), 0.0) if finite.size else 1.0
    top = high + 0.08 * (high - low) if high > low else low + 1.0  # all equal (all zero): a unit axis
    for ax, label in zip(axes[0], labels, strict=True):
        d = per_run[per_run["label"] == label].sort_values("seed")
        ax.bar(d["seed"].astype(str), d[column], color=colours[label], edgecolor="black", linewidth=0.5)
        mean = d[column].mean()
        ax.axhline(mean, color="black", linestyle="--", linewidth=1)
        ax.set_title(f"{wrap(label)}\nmean {mean:.1f} (dashed), n = {len(d)}", fontsize=9)
        ax.set_xlabel("round (seed)")
        ax.set_ylim(*(limits or (low, top)))
        ax.ticklabel_format(axis="y", style="plain", useOffset=False)
        if len(d) and (d[column] == 0).all():  # no bar to see: said, not an empty box
            ax.text(0.5, 0.5, f"every round: 0\n({ylabel})", transform=ax.transAxes, ha="center", va="center")
    axes[0][0].set_ylabel(ylabel)
    fig.suptitle(title)
    return fig


def success_rate_bars(per_run: pd.DataFrame, colours: dict) -> Figure:
    d = per_run.assign(success_pct=100 * per_run["success_rate"])
    return _per_variant_bars(
        d,
        "success_pct",
        "training episodes at the max score (%)",
        "Success rate per round",
        colours,
        (0.0, 100.0),
    )


def mean_score_bars(per_run: pd.DataFrame, colours: dict) -> Figure:
    return _per_variant_bars(per_run, "mean_score", f"mean {SCORE}", "Average score per round", colours)


def score_boxplots(episodes: pd.DataFrame, colours: dict) -> Figure:
    """Scores of every episode of each round."""
    labels = list(colours)
    fig, axes = plt.subplots(
        1,
        len(labels),
        figsize=(max(5.0, 4.2 * len(labels)), 4.0),
        squeeze=False,
        sharey=True,
        layout="constrained",
    )
    for ax, label in zip(axes[0], labels, strict=True):
        d = episodes[episodes["label"] == label]
        sns.boxplot(data=d, x="seed", y="score", color=colours[label], ax=ax, fliersize=1.5, linewidth=0.8)
        ax.set_title(f"{wrap(label)}\nn = {d['seed'].nunique()}", fontsize=9)
        ax.set_xlabel("round (seed)")
        ax.set_ylabel(SCORE)
    fig.suptitle("Scores per round (every training episode)")
    return fig


def score_distribution(episodes: pd.DataFrame, colours: dict) -> Figure:
    """Histogram and density of every episode's score, all rounds pooled, per variant."""
    counts = episodes.groupby("label")["seed"].nunique().to_dict()
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")

    def named(label: str) -> str:
        return wrap(with_n(label, counts), 40)

    shown = episodes.assign(label=episodes["label"].map(named))
    sns.histplot(
        data=shown,
        x="score",
        hue="label",
        hue_order=[named(v) for v in colours],
        palette={named(v): c for v, c in colours.items()},
        stat="density",
        common_norm=False,
        kde=bool(episodes.groupby("label")["score"].nunique().min() > 1),  # one value has no density
        bins=50,
        element="step",
        alpha=0.25,
        kde_kws={"cut": 0},  # no density beyond the scores that can occur
        ax=ax,
    )
    legend = ax.get_legend()
    if legend is not None:
        legend.set_title("variant (rounds)")
        sns.move_legend(ax, "upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_xlabel(SCORE)
    ax.set_ylabel("density")
    ax.set_title(f"Distribution of training-episode scores, all rounds pooled\n{n_text(counts)}")
    return fig


def round_learning_curves(episodes: pd.DataFrame, label: str, colour) -> Figure:
    """One panel per round: each episode's score and its 100-episode moving average."""
    d = episodes[episodes["label"] == label]
    seeds = sorted(d["seed"].unique())
    cols = min(5, len(seeds))
    rows = int(np.ceil(len(seeds) / cols))
    width = max(3.2 * cols, 7.0)  # the title's room, even over a single round
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(width, 2.6 * rows + 0.8),
        squeeze=False,
        sharex=True,
        sharey=True,
        layout="constrained",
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
    title = f"Learning curve of each round (n = {len(seeds)}): {label}"
    fig.suptitle(wrap(title, int(8 * width)), fontsize=11)
    return fig


def mean_learning_curves(
    bands: dict[str, pd.DataFrame], colours: dict, x: str = "episode", counts: dict[str, int] | None = None
) -> Figure:
    """Mean over rounds of the 100-episode moving average against ``x`` (the band's "episode" or
    "env_step" column), with its 95% bootstrap band where a variant has two rounds or more."""
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    banded = False
    for label, band in bands.items():
        ax.plot(band[x], band["mean"], color=colours[label], label=wrap(with_n(label, counts), 40))
        if band_drawn(counts, label) and np.isfinite(band["low"]).any():
            ax.fill_between(band[x], band["low"], band["high"], color=colours[label], alpha=0.25)
            banded = True
    ax.set_xlabel(x.replace("_", " "))
    ax.set_ylabel(f"{MOVING_AVERAGE}-episode average score")
    what = "Mean learning curve across rounds" + (" (95% bootstrap CI)" if banded else "")
    ax.set_title(what + (f", {n_text(counts)}" if counts else ""))
    _legend_outside(ax)
    return fig


def aggregate_intervals(
    estimates: pd.DataFrame,
    colours: dict,
    what: str,
    score_range: tuple[float, float],
    counts: dict[str, int] | None = None,
) -> Figure:
    """IQM, mean and median with 95% CIs (where there are two rounds or more), one row per variant
    (rliable's interval plot)."""
    metrics = list(dict.fromkeys(estimates["metric"]))
    labels = list(colours)
    fig, axes = plt.subplots(
        1,
        len(metrics),
        figsize=(3.6 * len(metrics) + 1.5, 0.6 * len(labels) + 1.8),
        sharey=True,
        layout="constrained",
    )
    intervals = False
    for ax, metric in zip(np.atleast_1d(axes), metrics, strict=True):
        for y, label in enumerate(labels):
            row = estimates[(estimates["metric"] == metric) & (estimates["label"] == label)]
            if row.empty:
                continue
            est, low, high = row[["estimate", "low", "high"]].to_numpy()[0]
            if np.isfinite(low) and np.isfinite(high):
                ax.barh(y, high - low, left=low, height=0.6, color=colours[label], alpha=0.7)
                intervals = True
            ax.plot([est, est], [y - 0.3, y + 0.3], color="black", linewidth=2)
        ax.set_yticks(range(len(labels)), [wrap(with_n(lbl, counts), 28) for lbl in labels], fontsize=8)
        ax.set_title(metric)
        ax.set_xlabel(what)
        low, high = score_range  # the whole score range: an interval's width reads the same in every panel
        ax.set_xlim(low - 0.02 * (high - low), high + 0.02 * (high - low))
    said = "point estimate and 95% bootstrap CI" if intervals else "point estimate (one round: no interval)"
    fig.suptitle(f"{what}: {said}" + (f", {n_text(counts)}" if counts else ""))
    return fig


def performance_profiles(
    profiles: dict[str, pd.DataFrame], colours: dict, what: str, counts: dict[str, int] | None = None
) -> Figure:
    fig, ax = plt.subplots(figsize=(9, 4.2), layout="constrained")
    banded = False
    for label, p in profiles.items():
        shown = wrap(with_n(label, counts), 40)
        ax.plot(p["tau"], p["fraction"], color=colours[label], label=shown, drawstyle="steps-post")
        if band_drawn(counts, label) and np.isfinite(p["low"]).any():
            ax.fill_between(p["tau"], p["low"], p["high"], color=colours[label], alpha=0.2, step="post")
            banded = True
    ax.set_xlabel(f"{what} threshold tau")
    ax.set_ylabel("fraction of runs with score >= tau")
    ax.set_ylim(-0.02, 1.02)
    title = "Performance profile" + (" (95% bootstrap band)" if banded else "")
    ax.set_title(title + (f", {n_text(counts)}" if counts else ""))
    _legend_outside(ax)
    return fig


def improvement_heatmap(
    table: pd.DataFrame, labels: list[str], counts: dict[str, int] | None = None
) -> Figure:
    """P(row variant > column variant) on the final score; labels broken at spaces only, the column
    labels slanted, the figure sized to its longest label."""
    grid = table.pivot(index="X", columns="Y", values="P(X > Y)").reindex(index=labels, columns=labels)
    shown = [wrap(with_n(x, counts), 30) for x in labels]
    grid.index, grid.columns = shown, shown
    longest = max((len(line) for x in shown for line in x.splitlines()), default=10)
    lines = max((x.count("\n") + 1 for x in shown), default=1)
    size = (
        1.3 * len(labels) + 0.09 * longest + 2.5,
        (0.55 + 0.2 * lines) * len(labels) + 0.08 * longest + 1.5,
    )
    fig, ax = plt.subplots(figsize=size, layout="constrained")
    sns.heatmap(
        grid, annot=True, fmt=".2f", vmin=0, vmax=1, cmap="vlag", cbar_kws={"label": "P(X > Y)"}, ax=ax
    )
    ax.set_xticks(ax.get_xticks(), shown, rotation=30, ha="right", rotation_mode="anchor", fontsize=8)
    ax.set_yticks(ax.get_yticks(), shown, rotation=0, fontsize=8)
    ax.grid(False)  # the theme's grid would cross the cells
    ax.set_xlabel("Y")
    ax.set_ylabel("X")
    ax.set_title(
        "Probability of improvement P(X > Y), final score" + (f"\n{n_text(counts)}" if counts else "")
    )
    return fig
