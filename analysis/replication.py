"""The seed paper's claims (shared/seed-paper.md) checked against our runs, one verdict per claim.

Each claim is measured the same way for every variant of the study, so the faithful preset's column
says whether we reproduce the paper and the corrected and tuned presets' columns say what the paper's
choices cost. Thresholds that turn a vague sentence ("about 40%", "most rounds") into a test are
written next to each claim.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.statistics import median_first_success

PAPER_EXPERIMENT = "cartpole_paper"
PERFECT_FROM_EPISODE = 800
PERFECT_SHARE = 0.9


@dataclass
class Measure:
    text: str  # what we measured, for the table
    holds: bool | None  # None: cannot be judged from these runs


@dataclass
class Claim:
    claim: str
    paper: str
    test: str  # how the sentence is turned into a check
    measure: Callable[[pd.DataFrame, pd.DataFrame], Measure]


def _success_near_40(per_run: pd.DataFrame, episodes: pd.DataFrame) -> Measure:
    rates = per_run["success_rate"].to_numpy()
    near = int(((rates >= 0.30) & (rates <= 0.50)).sum())
    text = (
        f"median {np.median(rates):.1%} (rounds {rates.min():.1%} to {rates.max():.1%}); "
        f"{near}/{rates.size} rounds within 30-50%"
    )
    return Measure(text, near > rates.size / 2)


def _never_reached(per_run: pd.DataFrame, episodes: pd.DataFrame) -> Measure:
    never = per_run[per_run["first_success_episode"].isna()]
    seeds = ", ".join(str(s) for s in never["seed"]) or "none"
    return Measure(
        f"{len(never)}/{len(per_run)} rounds never reach the max score (seeds: {seeds})", len(never) >= 1
    )


def _perfect_after_800(per_run: pd.DataFrame, episodes: pd.DataFrame) -> Measure:
    late = episodes[episodes["episode"] >= PERFECT_FROM_EPISODE]
    if late.empty:
        return Measure(f"n/a: runs shorter than {PERFECT_FROM_EPISODE} episodes", None)
    max_score = per_run.set_index("seed")["success_score"]
    share = late.groupby("seed").apply(lambda d: float((d["score"] >= max_score[d.name]).mean()))
    perfect = int((share >= PERFECT_SHARE).sum())
    median = median_first_success(per_run["first_success_episode"].to_numpy())
    median_first = f"{median:.0f}" if np.isfinite(median) else "never (most rounds)"
    text = (
        f"{perfect}/{len(share)} rounds at the max score in >= {PERFECT_SHARE:.0%} of episodes "
        f"{PERFECT_FROM_EPISODE}+ (share per round {share.min():.0%} to {share.max():.0%}); "
        f"median first max-score episode {median_first}"
    )
    return Measure(text, perfect > len(share) / 2)


def _large_spread(per_run: pd.DataFrame, episodes: pd.DataFrame) -> Measure:
    rates = per_run["success_rate"]
    spread = rates.max() - rates.min()
    means = per_run["mean_score"]
    text = (
        f"success rate spans {100 * spread:.1f} percentage points; mean score per round "
        f"{means.min():.0f} to {means.max():.0f}"
    )
    return Measure(text, bool(spread >= 0.20) if len(per_run) > 1 else None)


def _early_100_200(per_run: pd.DataFrame, episodes: pd.DataFrame) -> Measure:
    first = per_run.set_index("seed")["first_success_episode"]
    early = episodes[episodes["episode"] < episodes["seed"].map(first).fillna(np.inf)]
    if early.empty:
        return Measure("n/a: every round succeeded at once", None)
    share = float(early["score"].between(100, 200).mean())
    return Measure(f"{share:.0%} of the episodes before a round's first max score are 100-200", share >= 0.5)


def _hard_to_sustain(per_run: pd.DataFrame, episodes: pd.DataFrame) -> Measure:
    rows = per_run.set_index("seed")
    after = episodes[episodes["episode"] > episodes["seed"].map(rows["first_success_episode"]).fillna(np.inf)]
    if after.empty:
        return Measure("n/a: no round reached the max score", None)
    at_max = after["score"] >= after["seed"].map(rows["success_score"])
    share = float(at_max.mean())
    return Measure(f"{share:.0%} of the episodes after a round's first max score are at the max", share < 0.5)


CLAIMS = [
    Claim(
        "Success rate of about 40% in most rounds",
        "~40% in most rounds (training episodes included)",
        "more than half the rounds within 30-50%",
        _success_near_40,
    ),
    Claim(
        "Some rounds never reach 500",
        "round 8 never reached 500; rounds 8 and 9 struggled",
        "at least one round never reaches the max score",
        _never_reached,
    ),
    Claim(
        "Plays perfectly after about 800 episodes",
        "a first run plays perfectly after ~800 episodes",
        f"most rounds at the max score in >= {PERFECT_SHARE:.0%} of episodes {PERFECT_FROM_EPISODE}+",
        _perfect_after_800,
    ),
    Claim(
        "Large spread between rounds",
        "box plots 'all over the place'; e.g. 0.7% and 37% success in two rounds",
        "success rates span >= 20 percentage points",
        _large_spread,
    ),
    Claim(
        "Early training mostly 100-200 steps",
        "early training mostly between 100 and 200 steps, then quick breakthroughs to 500",
        "at least half the episodes before the first max score are 100-200",
        _early_100_200,
    ),
    Claim(
        "Sustaining 500 after the first success was hard",
        "sustaining 500 after the first success was hard",
        "under half the episodes after the first max score are at the max",
        _hard_to_sustain,
    ),
]


def verdict(m: Measure) -> str:
    return {True: "reproduced", False: "not reproduced", None: "cannot tell"}[m.holds]


def replication_table(per_run: pd.DataFrame, episodes: pd.DataFrame, paper_label: str) -> pd.DataFrame:
    """One row per claim: the paper's figure, ours with the faithful preset and its verdict, then the
    same measure for every other variant of the study."""
    labels = [paper_label] + [v for v in dict.fromkeys(per_run["label"]) if v != paper_label]
    rows = []
    for c in CLAIMS:
        row = {"claim": c.claim, "the paper": c.paper, "test": c.test}
        for label in labels:
            m = c.measure(
                per_run[per_run["label"] == label].reset_index(drop=True),
                episodes[episodes["label"] == label],
            )
            row[label] = m.text
            if label == paper_label:
                row["verdict"] = verdict(m)
        rows.append(row)
    df = pd.DataFrame(rows)
    order = ["claim", "the paper", paper_label, "verdict", "test", *labels[1:]]
    return df[order]
