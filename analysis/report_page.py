"""The report's page: its Markdown (``report.md``) from a study's numbers, and that Markdown as HTML
(``report.html``), with every text that came from the store (study, run and variant names, tags,
reasons) inert: no link, image, HTML or table cell can form from it.

    write_page(study, drawn, build_s)  the page's Markdown: verdict, summary, replication, figures
    html_page(title, page, own)        the page as HTML, images only of the report's ``own`` files
    page_tables(table)                 the summary as the page shows it: verdict, main, the rest
    md_text(text), md_code(text)       store text as inert Markdown / as a code span
    md_table(df)                       a table whose text cells are inert Markdown
    to_html(page, own)                 Markdown -> HTML, raw HTML shown as text
"""

from __future__ import annotations

import html
import re
from datetime import datetime, timezone
from xml.etree import ElementTree

import markdown
import pandas as pd
from markdown.treeprocessors import Treeprocessor

from analysis.statistics import CONFIDENCE, RANDOM_STATE, REPS_CURVE, REPS_POINT
from analysis.study import FINAL, MIN_CI_ROUNDS, Study, ci_text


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


def html_page(title: str, page: str, own: set[str]) -> str:
    """``report.html``: the page's Markdown as HTML (``to_html``) under an escaped title."""
    return HTML.format(title=html.escape(title), body=to_html(page, own))


def md_table(df: pd.DataFrame) -> str:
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


def write_page(study: Study, drawn: dict[str, str], build_s: float) -> str:
    """``report.md``: the study's page, section by section; ``drawn`` names each figure's file (key ->
    file name, ``report.figures_of``'s keys and the videos'), ``build_s`` how long the report took."""
    lines = [
        *_opening(study),
        *_summary(study),
        *_replication(study),
        *_paper_figures(study, drawn),
        *_policies(study, drawn),
        *_robust_statistics(study, drawn),
        *_definitions(build_s),
    ]
    return "\n".join(lines) + "\n"


def _opening(study: Study) -> list[str]:
    """The title, what was read from where, and what was left out of every number (and why)."""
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
            md_table(d.left_out),
            "",
        ]
    if d.shared_overrides:
        shared = md_code(d.shared_overrides)
        lines += [f"Overrides shared by every variant (left out of their names): {shared}", ""]
    return lines + [f"Note: {md_text(n)}." for n in d.notes] + ([""] if d.notes else [])


def _summary(study: Study) -> list[str]:
    """The verdict (greedy evaluation against the solved score), then the summary per variant."""
    verdict, main, more = page_tables(study.table)
    return [
        "## Verdict",
        "",
        "Each round's final greedy evaluation on fresh episodes against the env's solved score: the seeds "
        f"that solved it (95% Wilson interval), the IQM of their scores (95% bootstrap interval, from "
        f"{MIN_CI_ROUNDS} rounds on), and how long solving took.",
        "",
        md_table(verdict),
        "",
        "## Summary per variant",
        "",
        "Success rate is the seed paper's: the share of a round's *training* episodes (exploring) that "
        "reached the max score; the verdict above is the greedy evaluation's.",
        "",
        md_table(main),
        "",
        "More per variant (all of it in summary.csv):",
        "",
        md_table(more),
        "",
    ]


def _replication(study: Study) -> list[str]:
    """The seed paper's claims and their verdicts, where the study ran the paper's preset."""
    if study.replication is None:
        return []
    return [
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
        md_table(study.replication),
        "",
    ]


def _paper_figures(study: Study, drawn: dict[str, str]) -> list[str]:
    """The seed paper's figures, then each variant's learning curves round by round."""
    lines = [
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
    return lines


def _policies(study: Study, drawn: dict[str, str]) -> list[str]:
    """Each variant's median seed playing greedily, where it was trained with ``eval.video=true``."""
    with_video = [label for label in study.labels if f"video:{label}" in drawn]
    if not with_video:
        return []
    lines = [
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
    return lines


def _robust_statistics(study: Study, drawn: dict[str, str]) -> list[str]:
    """Mean learning curves with bootstrap bands, the final score's aggregates and profile, P(X > Y)."""
    lines = [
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
        lines += ["Figure legends use short names:", "", md_table(legend), ""]
    if "aggregates" in drawn:
        lines += [
            f"![Aggregates of the final score]({drawn['aggregates']})",
            "",
            f"Final score = the {FINAL} of each run (its greedy policy after training).",
            "",
            md_table(_aggregates(study)),
            "",
            f"![Performance profile]({drawn['profile']})",
            "",
        ]
    if "improvement" in drawn:
        lines += [
            f"![Probability of improvement]({drawn['improvement']})",
            "",
            md_table(_improvement(study)),
            "",
        ]
    return lines


def _aggregates(study: Study) -> pd.DataFrame:
    """IQM, mean and median of the final score per variant, each with its interval."""
    est = study.estimates.assign(
        value=[ci_text(e, lo, hi) for e, lo, hi in study.estimates[["estimate", "low", "high"]].to_numpy()]
    ).pivot(index="label", columns="metric", values="value")
    est = est.reindex(index=[x for x in study.labels if x in est.index], columns=["IQM", "mean", "median"])
    return est.reset_index().rename(columns={"label": "variant"})


def _improvement(study: Study) -> pd.DataFrame:
    """P(X > Y) for every ordered pair of variants, with its interval."""
    return study.improvement.assign(
        **{
            "P(X > Y) [95% CI]": [
                ci_text(p, lo, hi, "{:.2f}")
                for p, lo, hi in study.improvement[["P(X > Y)", "low", "high"]].to_numpy()
            ]
        }
    )[["X", "Y", "P(X > Y) [95% CI]"]]


def _definitions(build_s: float) -> list[str]:
    """What each measure means, and how the intervals were drawn."""
    return [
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
