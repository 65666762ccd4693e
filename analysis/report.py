"""Build ``reports/<study>/``: figures, CSV tables and one page (report.md and report.html).

    python -m analysis.report                          # every study in ./mlflow.db
    python -m analysis.report --study paper10 --experiment cartpole_paper
    python -m analysis.report --newest --store http://127.0.0.1:5000

Reads MLflow through its API only. Runs that are RUNNING, FAILED or KILLED, or that lack the
per-episode metric, are listed in the report and left out of every number. The study's numbers are
``analysis/study.py``'s, its page ``analysis/report_page.py``'s; this module draws the figures, copies
the videos, writes the folder and is the command line:

    build_report(client, uri, study, experiment, out)  one study's folder
    figures_of(study), draw(study, folder)             every figure of a study, and saved
    fetch_videos(client, study, folder)                each variant's median-seed video
    check_study_name(study)                            the command line's check of --study
    console_table(table)                               a table for the terminal
    main(argv)                                         ``python -m analysis.report``
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
from matplotlib.figure import Figure

from analysis import figures
from analysis.report_page import html_page, page_tables, write_page
from analysis.runs import ReportError, default_store, list_studies, load_study, open_store
from analysis.study import FINAL, Study, analyse, score_range
from dqnrepro.uris import without_credentials


def _slug(text: str) -> str:
    """A file or folder name from any text: never a path, never '.' or '..', and distinct for distinct
    texts (``my study`` and ``my_study`` are two studies: a text the name does not spell exactly gets a
    hash of itself)."""
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_.")[:80] or "variant"
    if slug == text and not HASHED.fullmatch(text):
        return slug
    return f"{slug}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


HASHED = re.compile(r".*-[0-9a-f]{8}")  # what a hashed name looks like: a text that does is hashed too


def check_study_name(study: str) -> None:
    """A study becomes a folder under --out: refuse what would be a path (training refuses it too)."""
    if not study or study in (".", "..") or any(c in study for c in "/\\") or any(ord(c) < 32 for c in study):
        raise ReportError(
            f"--study ({study!r}) must be a study name, not a path: no '/', '\\' or control characters, "
            "and not '.' or '..'"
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
    page = write_page(s, drawn, time.perf_counter() - start)
    (folder / "report.md").write_text(page)
    (folder / "report.html").write_text(html_page(f"dqnrepro study {study}", page, set(drawn.values())))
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
