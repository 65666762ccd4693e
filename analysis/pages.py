"""`make pages`: the docs pages that quote results, generated from the ledger (``analysis/ledger.py``)
alone, so that a fresh clone with no MLflow store regenerates them and a test holds them to it.

    python -m analysis.pages            # every page below, from results/
    python -m analysis.pages --check    # exit 1 if a committed page differs from what the ledger gives

Each page is a ``Page``: its study in the ledger, what its variants are (the prose that does not depend
on the numbers) and how its variants are named; everything measured (the table, the intervals, the
machine, the code revision, the dates, the wall time and the performance profile's data) comes from the
ledger's rows. A figure is drawn from a CSV written beside it, which the test compares (the PNG's bytes
depend on the plotting library's version).
"""

from __future__ import annotations

import argparse
import html
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis import ledger as ledger_module
from analysis.ledger import Ledger
from analysis.statistics import (
    CONFIDENCE,
    REPS_POINT,
    bootstrap_ci,
    iqm,
    mean,
    performance_profile,
    probability_of_improvement,
    wilson_interval,
)

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PROFILE_TAUS = 101  # thresholds from the lowest to the highest final score


@dataclass(frozen=True)
class Page:
    name: str  # docs/<name>.md, docs/<name>_profile.png and .csv
    study: str  # its rows in the ledger
    title: str
    commands: tuple[str, ...]
    about: str  # what the variants are: prose that holds whatever the numbers
    group: str  # the config group whose option names a variant (ablation=per -> "per")
    names: tuple[tuple[str, str], ...]  # (option, row name), in the table's order; the first is the base


PAGES = [
    Page(
        name="ablation_cartpole",
        study="ablation_cartpole",
        title="Ablation on CartPole-v1: DQN and the Rainbow-era ingredients",
        commands=(
            "python -m dqnrepro.train -m +experiment=ablation_cartpole hydra.launcher.n_jobs=2 "
            "study=ablation_cartpole",
            "python -m analysis.ledger export --study ablation_cartpole && make pages",
        ),
        about=(
            "The `cartpole_corrected` preset (MLP 128x128, 50k env steps, AdamW 5e-4 amsgrad, soft target "
            "tau 0.005, linear epsilon over 10k steps, batch 128, replay 50k) as DQN and with one "
            "ingredient switched on per variant (`conf/ablation/`), five seeds per variant in one process of "
            "five agents, one torch thread per process. Final eval: 10 greedy episodes per agent at the end "
            "of its budget; solved: a final eval mean >= 475 (95% Wilson interval). Success rate: the share "
            "of an agent's training episodes that reached 500. Other intervals: 95% percentile bootstrap "
            "over the seeds."
        ),
        group="ablation",
        names=(
            ("dqn", "DQN"),
            ("double", "+ Double (`agent.double_dqn`)"),
            ("dueling", "+ Dueling (`network.dueling`)"),
            ("per", "+ PER (`replay=prioritized`)"),
            ("nstep3", "+ 3-step returns (`replay.n_step=3`)"),
            ("all", "all four"),
        ),
    ),
    Page(
        name="ablation_rainbow_cartpole",
        study="ablation_rainbow_cartpole",
        title="The Rainbow ablation on CartPole-v1",
        commands=(
            "python -m dqnrepro.train -m +experiment=ablation_rainbow_cartpole hydra.launcher.n_jobs=2 "
            "study=ablation_rainbow_cartpole",
            "python -m analysis.ledger export --study ablation_rainbow_cartpole && make pages",
        ),
        about=(
            "The `rainbow_cartpole` preset (C51 with 51 atoms on [0, 100], Double, dueling, noisy layers "
            "with sigma0 0.01 and epsilon 0, PER with alpha 0.5 and beta 0.4 -> 1, 3-step returns; 8 envs "
            "per agent, MLP 128x128, AdamW 9.1e-3, soft target 0.254 per iteration, batch 64 after 250 env "
            "steps, replay 50k, at most 50k env steps, stopped at its first periodic greedy eval of 500; "
            "chosen by a search on seeds 900-905) and the preset minus each of its six ingredients "
            "(`conf/rainbow_ablation/`), as in Hessel et al. 2018, Fig. 3; five seeds per variant in one "
            "process of five agents, one torch thread per process. Final eval: 10 fresh greedy episodes "
            "per agent when it stopped or at the end of its budget (the mean weights of a noisy network); "
            "solved: a final eval mean >= 475 (95% Wilson interval). Success rate: the share of an agent's "
            "training episodes that reached 500. Other intervals: 95% percentile bootstrap over the seeds. "
            "Minus its distributional head, the variant keeps the preset's noisy sigma0 0.01 and epsilon 0: "
            "read that row as these settings without C51, not as DQN. The ledger keeps the runs of the "
            "preset's earlier settings (64x64, lr 1e-3, tau 0.01, no stop: 4/5 for the full Rainbow); this "
            "page shows each variant's newest."
        ),
        group="rainbow_ablation",
        names=(
            ("full", "Rainbow (`rainbow_cartpole`)"),
            ("no_distributional", "- distributional (C51 -> expected Q)"),
            ("no_double", "- Double"),
            ("no_dueling", "- dueling"),
            ("no_noisy", "- noisy nets (epsilon-greedy)"),
            ("no_per", "- PER (uniform replay)"),
            ("nstep1", "- multi-step (1-step returns)"),
        ),
    ),
]


def _ci(estimate: float, low: float, high: float, fmt: str = "{:.1f}") -> str:
    return (
        fmt.format(estimate)
        if np.isnan(low)
        else f"{fmt.format(estimate)} [{fmt.format(low)}, {fmt.format(high)}]"
    )


def _estimate(values: np.ndarray, statistic) -> str:
    low, high = bootstrap_ci((values,), statistic)
    return _ci(float(statistic(values)), float(low), float(high))


def _option(variant: str, group: str) -> str:
    for token in variant.split():
        key, _, value = token.lstrip("+").partition("=")
        if key == group:
            return value
    return ""


def rows_by_variant(ledger: Ledger, page: Page) -> dict[str, pd.DataFrame]:
    """The page's rows, by row name in the table's order (a variant with no rows is left out), each
    variant's of its newest settings only (an ablation rerun after its preset changed replaces the old)."""
    agents = ledger.study(page.study).agents
    options = agents["variant"].map(lambda v: _option(v, page.group))
    names = dict(page.names)
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ValueError(f"{page.study}: rows of variants {unknown} that the page does not name")
    return {
        name: ledger_module.newest_settings(agents[options == option])
        for option, name in page.names
        if (options == option).any()
    }


def variant_table(groups: dict[str, pd.DataFrame]) -> pd.DataFrame:
    rows = []
    for name, d in groups.items():
        final = d["final_eval_mean"].to_numpy(dtype=float)
        rate = 100 * d["success_rate"].to_numpy(dtype=float)
        solved = int((d["final_eval_mean"] >= d["solved_score"]).sum())
        low, high = wilson_interval(solved, len(d))
        rows.append(
            {
                "variant": name,
                "seeds": len(d),
                "success rate % [95% CI]": _estimate(rate, mean),
                "final eval IQM [95% CI]": _estimate(final, iqm),
                "final eval mean": f"{final.mean():.1f}",
                "solved [95% Wilson]": f"{solved}/{len(d)} [{100 * low:.0f}, {100 * high:.0f}]%",
                "env steps/s per agent": f"{np.median(d['env_steps'] / d['wall_s']):.0f}",
            }
        )
    return pd.DataFrame(rows)


def improvements_over_base(groups: dict[str, pd.DataFrame]) -> list[str]:
    """P(variant > base) on the final eval for every variant, its interval, and whether it holds 0.5."""
    (base_name, base), *others = groups.items()
    lines = []
    for name, d in others:
        x, y = d["final_eval_mean"].to_numpy(dtype=float), base["final_eval_mean"].to_numpy(dtype=float)
        low, high = bootstrap_ci((x, y), probability_of_improvement)
        p = float(probability_of_improvement(x, y))
        verdict = "holds 0.5" if low <= 0.5 <= high else ("above 0.5" if low > 0.5 else "below 0.5")
        lines.append(f"| {name} | {_ci(p, float(low), float(high), '{:.2f}')} | {verdict} |")
    return [f"| variant | P(variant > {base_name}) [95% CI] | interval |", "|:--|:--|:--|", *lines]


def profile_data(groups: dict[str, pd.DataFrame]) -> pd.DataFrame:
    scores = pd.concat(groups.values())["final_eval_mean"].to_numpy(dtype=float)
    taus = np.linspace(scores.min(), scores.max(), PROFILE_TAUS)
    tables = [
        performance_profile(d["final_eval_mean"].to_numpy(dtype=float), taus).assign(
            variant=name, runs=len(d)
        )
        for name, d in groups.items()
    ]
    return pd.concat(tables, ignore_index=True)[["variant", "runs", "tau", "fraction", "low", "high"]]


def _wall(agents: pd.DataFrame) -> str:
    """A job's wall time is its slowest agent's (they train together): the jobs' sum, and the time from
    the first agent's start to the last one's end (less when jobs ran at once), in minutes."""
    per_job = agents.groupby("variant")["wall_s"].max()
    ended = pd.to_datetime(agents["finished_at"])
    started = ended - pd.to_timedelta(agents["wall_s"], unit="s")
    elapsed = (ended.max() - started.min()).total_seconds()
    return (
        f"{per_job.sum() / 60:.0f} minutes of training over its {len(per_job)} jobs, "
        f"{elapsed / 60:.0f} minutes from the first start to the last end"
    )


def render(ledger: Ledger, page: Page) -> tuple[str, pd.DataFrame]:
    """The page's Markdown and its profile's data."""
    groups = rows_by_variant(ledger, page)
    agents = pd.concat(groups.values())
    dates = sorted(agents["finished_at"].str[:10].unique())
    when = dates[0] if len(dates) == 1 else f"{dates[0]} to {dates[-1]}"
    commits = ", ".join(sorted(agents["code_commit"].str[:10].unique()))
    seeds = sorted(agents["seed"].unique())
    lines = [
        f"# {page.title} (measured {when})",
        "",
        "Generated by `make pages` from the ledger (`results/`, study "
        f"`{page.study}`); do not edit by hand. Reproduce it with:",
        "",
        *[f"    {command}" for command in page.commands],
        "",
        page.about,
        "",
        f"Measured: seeds {seeds[0]}-{seeds[-1]} per variant, on "
        f"{ledger_module.machines(agents)}; code {commits}; {_wall(agents)}. "
        f"Intervals: {CONFIDENCE:.0%}, {REPS_POINT:,} bootstrap resamples.",
        "",
        variant_table(groups).to_markdown(index=False),
        "",
        "Probability of improvement over the first row, on the final eval (Mann-Whitney, ties 1/2):",
        "",
        *improvements_over_base(groups),
        "",
        f"![Performance profile]({page.name}_profile.png)",
        "",
        f"The profile's data: [{page.name}_profile.csv]({page.name}_profile.csv).",
        "",
    ]
    return "\n".join(lines), profile_data(groups)


def draw_profile(profile: pd.DataFrame, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from analysis import figures

    names = list(dict.fromkeys(profile["variant"]))
    # a legend is not Markdown, and names its variant only: "+ Double (agent.double_dqn)" is "+ Double"
    shown = {name: re.sub(r" \(.*\)$", "", name.replace("`", "")) for name in names}
    if len(set(shown.values())) < len(names):
        shown = {name: name.replace("`", "") for name in names}
    profiles = {shown[name]: profile[profile["variant"] == name] for name in names}
    counts = {shown[name]: int(profile.loc[profile["variant"] == name, "runs"].iloc[0]) for name in names}
    fig = figures.performance_profiles(profiles, figures.palette(list(profiles)), "final eval", counts)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _safe_text(ledger: Ledger) -> Ledger:
    """Every text cell as it may stand in a page's Markdown: HTML escaped (a crafted ledger's ``<script>``
    is shown, not run) and a table's ``|`` kept inside its cell. The one place pages take text from."""

    def safe(value: Any) -> Any:
        return html.escape(value, quote=False).replace("|", "&#124;") if isinstance(value, str) else value

    return Ledger(ledger.agents.map(safe), ledger.curves.map(safe), ledger.evals.map(safe))


def generate(folder: Path = ledger_module.LEDGER, docs: Path = DOCS, draw: bool = True) -> dict[Path, str]:
    """Every page's files from the ledger in ``folder``: path -> text (the PNGs drawn if ``draw``). An
    ablation page whose study has no rows yet is left as it is; the zoo's page lists what it lacks."""
    ledger = _safe_text(ledger_module.read(folder))
    written: dict[Path, str] = {}
    for page in PAGES:
        if ledger.study(page.study).agents.empty:
            continue
        text, profile = render(ledger, page)
        written[docs / f"{page.name}.md"] = text
        written[docs / f"{page.name}_profile.csv"] = profile.to_csv(
            index=False, float_format="%.6g", lineterminator="\n"
        )
        if draw:
            draw_profile(profile, docs / f"{page.name}_profile.png")
    from analysis import zoo

    text, profiles = zoo.render(ledger, zoo.read_estimate(folder))
    written[docs / "zoo.md"] = text
    for stem, profile in profiles.items():
        written[docs / f"{stem}.csv"] = profile.to_csv(index=False, float_format="%.6g", lineterminator="\n")
        if draw:
            draw_profile(profile, docs / f"{stem}.png")
    from analysis import minatar

    if not ledger.study(minatar.STUDY).agents.empty:
        text, curves = minatar.render(ledger, minatar.read_estimate(folder))
        written[docs / "minatar.md"] = text
        written[docs / "minatar_curves.csv"] = curves.to_csv(
            index=False, float_format="%.6g", lineterminator="\n"
        )
        if draw:
            minatar.draw_curves(curves, docs / "minatar_curves.png")
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.pages", description=__doc__.split("\n")[0])
    parser.add_argument("--ledger", type=Path, default=ledger_module.LEDGER)
    parser.add_argument(
        "--check", action="store_true", help="compare with the committed pages, write nothing"
    )
    args = parser.parse_args(argv)
    try:
        pages = generate(args.ledger, draw=not args.check)
    except ValueError as err:  # a ledger that is not one dqnrepro wrote: named, nothing written
        print(f"pages: {err}", file=sys.stderr)
        return 2
    stale = [path for path, text in pages.items() if not path.is_file() or path.read_text() != text]
    if args.check:
        for path in stale:
            print(f"pages: {path.relative_to(ROOT)} differs from what the ledger gives: run make pages")
        return 1 if stale else 0
    for path, text in pages.items():
        path.write_text(text)
        print(f"pages: {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
