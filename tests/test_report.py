"""make report: numbers checked against hand-computed ones, figures drawn, bad stores refused clearly.

Runs are written through MLflow's API into a real SQLite store, as training writes them; one test
trains two real variants first.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
from mlflow.entities import Metric, Param, RunTag
from mlflow.tracking import MlflowClient

from analysis import figures
from analysis.report import build_report, main
from analysis.runs import ReportError, load_study, open_store, short_labels
from analysis.statistics import (
    aggregate_estimates,
    bootstrap_ci,
    curve_area,
    curve_at_env_steps,
    env_step_curve_band,
    iqm,
    probability_of_improvement,
    steps_to_average,
    wilson_interval,
)
from analysis.study import analyse, time_to_solve_columns

# Per-seed episode scores and final evaluations, chosen so every value is easy to work out by hand.
SCORES = {
    0: [10, 500, 500, 20],  # success 2/4, mean 257.5, first success 1
    1: [100, 200, 300, 500],  # success 1/4, mean 275, first success 3
    2: [50, 60, 70, 80],  # never: success 0, mean 65
    3: [500, 500, 500, 500],  # success 1, mean 500, first success 0
}
FINALS = {0: 100.0, 1: 200.0, 2: 300.0, 3: 400.0}


def log_run(
    client: MlflowClient,
    experiment_id: str,
    study: str,
    variant: str,
    seed: int,
    scores: list[float] | None,
    final_eval: float | None,
    status: str = "FINISHED",
    reason: str | None = None,
) -> str:
    tags = {"study": study, "variant": variant, "seed": str(seed)}
    run_id = client.create_run(experiment_id, run_name=f"test/seed{seed}", tags=tags).info.run_id
    client.log_batch(run_id, params=[Param("env.success_score", "500"), Param("env.solved_score", "475")])
    now = int(time.time() * 1000)
    metrics = [Metric("episode/return", float(s), now, i) for i, s in enumerate(scores or [])]
    ended = np.cumsum(scores or [])  # CartPole: an episode's return is its length
    metrics += [Metric("episode/env_step", float(e), now, i) for i, e in enumerate(ended)]
    if final_eval is not None:
        metrics += [
            Metric("summary/final_eval_mean", final_eval, now, 0),
            Metric("summary/wall_time_s", 10.0, now, 0),
        ]
        metrics += [Metric("summary/env_steps_per_s", 1000.0, now, 0)]
    if metrics:
        client.log_batch(run_id, metrics=metrics)
    if reason:
        client.log_batch(run_id, tags=[RunTag("status_reason", reason)])
    if status != "RUNNING":
        client.set_terminated(run_id, status)
    return run_id


@pytest.fixture
def store(tmp_path: Path) -> tuple[str, MlflowClient, str]:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri)
    return uri, client, client.create_experiment("cartpole_paper", artifact_location=str(tmp_path / "art"))


def fill_known(client: MlflowClient, experiment_id: str, study: str = "known") -> None:
    for seed, scores in SCORES.items():
        log_run(client, experiment_id, study, "+experiment=cartpole_paper", seed, scores, FINALS[seed])


def test_every_table_value_equals_the_hand_computed_one(store):
    uri, client, exp = store
    fill_known(client, exp)
    s = analyse(load_study(client, "known", tracking_uri=uri))
    per_run = s.per_run.set_index("seed")
    assert per_run["success_rate"].to_dict() == {0: 0.5, 1: 0.25, 2: 0.0, 3: 1.0}
    assert per_run["mean_score"].to_dict() == {0: 257.5, 1: 275.0, 2: 65.0, 3: 500.0}
    assert per_run["last100_mean"].to_dict() == per_run["mean_score"].to_dict()  # fewer than 100 episodes
    assert per_run["first_success_episode"].fillna(-1).to_dict() == {0: 1.0, 1: 3.0, 2: -1.0, 3: 0.0}
    row = s.table.iloc[0]
    assert row["seeds"] == 4
    assert row["episodes (median)"] == "4"
    assert row["success rate % [95% CI]"].startswith("43.8 [")  # (50 + 25 + 0 + 100) / 4
    assert row["mean score [95% CI]"].startswith("274.4 [")  # (257.5 + 275 + 65 + 500) / 4
    # first successes 1, 3, never, 0 -> sorted 0, 1, 3, inf -> median (1 + 3) / 2
    assert row["median first max-score episode"] == "2 (3/4 reached)"
    assert row["final eval IQM [95% CI]"].startswith("250.0 [")  # middle two of 100..400
    assert row["final eval mean"] == "250.0"
    assert row["solved (eval >= threshold) [95% Wilson CI]"] == "0/4 [0, 49]%"  # Wilson: z^2/(n+z^2)
    # four episodes, fewer than the 100 the average needs: no run reaches it
    assert row["env steps to a 100-episode mean >= threshold (median)"] == "not reached by half (0/4 reached)"
    # seed 3: 500 from its first episode (ending at env step 500) of a 2,000-step run: 1,500 steps x 500
    assert per_run.loc[3, "curve_area"] == pytest.approx(1500 * 500 / 2000)
    est = s.estimates.set_index("metric")["estimate"]
    assert est.to_dict() == {"IQM": 250.0, "mean": 250.0, "median": 250.0}
    # the replication verdicts are computed from the same numbers
    rep = s.replication.set_index("claim")
    assert rep.loc["Some rounds never reach 500", "verdict"] == "reproduced"
    assert "1/4 rounds never reach" in rep.loc["Some rounds never reach 500", "cartpole_paper"]
    assert rep.loc["Success rate of about 40% in most rounds", "verdict"] == "not reproduced"


def test_statistics_match_their_definitions():
    x = np.array([1.0, 2.0, 3.0, 4.0, 100.0, 7.0, 8.0, 9.0])
    assert iqm(x) == pytest.approx(np.mean([3.0, 4.0, 7.0, 8.0]))
    y = np.array([1.0, 2.0, 3.0])
    z = np.array([2.0, 2.0, 0.0])
    # y_i > z_j: 1 beats 0 | 2 beats 0 and ties 2, 2 (1/2 each) | 3 beats all three -> 6 / 9
    assert probability_of_improvement(y, z) == pytest.approx((1 + 1 + 1 + 3) / 9)
    assert probability_of_improvement(y, z) + probability_of_improvement(z, y) == pytest.approx(1.0)


def test_steps_to_a_solved_average_on_hand_worked_runs():
    steps = np.cumsum([10, 20, 30, 40, 50])  # episodes end at env steps 10, 30, 60, 100, 150
    # window 2: means 15, 25, 35, 45 of episodes (0,1) .. (3,4); >= 30 first with episodes 2 and 3
    assert steps_to_average(np.array([10, 20, 30, 40, 50]), steps, 30.0, window=2) == 100.0
    assert np.isnan(steps_to_average(np.array([10, 20, 30, 40, 50]), steps, 46.0, window=2))  # never
    assert np.isnan(steps_to_average(np.array([500.0]), steps[:1], 475.0, window=2))  # too few episodes
    # a run that reaches the threshold sooner has the smaller number, though both end at the same score
    fast, slow = np.array([475.0, 475, 475, 475]), np.array([0.0, 475, 475, 475])
    assert steps_to_average(fast, steps[:4], 475.0, window=2) < steps_to_average(
        slow, steps[:4], 475.0, window=2
    )


def test_wilson_interval_on_hand_worked_counts():
    z = 1.959963984540054  # the 97.5% normal quantile
    for k, n in [(19, 20), (0, 4), (10, 10), (7, 10)]:
        p = k / n
        centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
        half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
        assert wilson_interval(k, n) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert wilson_interval(19, 20) == pytest.approx((0.7639, 0.9911), abs=1e-4)  # 19/20 is not proof of 95%
    assert np.isnan(wilson_interval(0, 0)).all()


def test_learning_curve_by_env_step_on_hand_worked_runs():
    # episodes of 10, 20 and 30 steps end at env steps 10, 30 and 60
    curve = curve_at_env_steps(
        np.array([10.0, 20.0, 30.0]), np.array([10.0, 30.0, 60.0]), np.array([5, 10, 29, 30, 100])
    )
    np.testing.assert_array_equal(curve, [np.nan, 10.0, 10.0, 15.0, 20.0])
    runs = [
        (np.array([10.0, 20.0]), np.array([10.0, 30.0]), 40.0),
        (np.array([30.0]), np.array([20.0]), 60.0),
    ]
    band = env_step_curve_band(runs, points=3)  # from the later first end (20) to the shorter run (40)
    np.testing.assert_array_equal(band["env_step"], [20.0, 30.0, 40.0])
    np.testing.assert_array_equal(band["mean"], [(10 + 30) / 2, (15 + 30) / 2, (15 + 30) / 2])
    assert (band["low"] <= band["mean"]).all() and (band["mean"] <= band["high"]).all()
    assert env_step_curve_band([(np.array([1.0]), np.array([np.nan]), 10.0)]).empty  # no env steps logged


def test_short_legend_names():
    assert short_labels(["ablation_cartpole ablation=all", "ablation_cartpole ablation=dqn"]) == {
        "ablation_cartpole ablation=all": "all",
        "ablation_cartpole ablation=dqn": "dqn",
    }
    assert short_labels(["cartpole", "cartpole optimizer.lr=0.01"]) == {
        "cartpole": "cartpole",
        "cartpole optimizer.lr=0.01": "optimizer.lr=0.01",
    }
    assert short_labels(["cartpole", "cartpole_tuned"]) == {
        "cartpole": "cartpole",
        "cartpole_tuned": "cartpole_tuned",
    }
    # two variants that would both be called "x": the full names
    assert short_labels(["a g=x", "a +g=x"]) == {"a g=x": "a g=x", "a +g=x": "a +g=x"}


def test_learning_curve_area_on_hand_worked_runs():
    # returns 10, 20, 30 ending at env steps 10, 30, 60 of a 100-step run: 0 for steps 0-10, then 10
    # for 20 steps, 20 for 30 steps, 30 for the last 40: (0 + 200 + 600 + 1200) / 100
    assert curve_area(np.array([10, 20, 30]), np.array([10, 30, 60]), 100) == 20.0
    # the same final return reached sooner has the larger area
    assert curve_area(np.array([500.0, 500]), np.array([500, 1000]), 2000) > curve_area(
        np.array([10.0, 500]), np.array([500, 1000]), 2000
    )
    assert np.isnan(curve_area(np.array([1.0]), np.array([np.nan]), 10))  # env steps not logged


def test_intervals_contain_the_estimate_shrink_with_more_seeds_and_are_reproducible():
    rng = np.random.default_rng(0)
    few, many = rng.normal(300, 80, size=5), rng.normal(300, 80, size=80)
    a_few, a_many = aggregate_estimates(few), aggregate_estimates(many)
    for est in (a_few, a_many):
        assert (est["low"] <= est["estimate"]).all() and (est["estimate"] <= est["high"]).all()
    width = lambda e: (e["high"] - e["low"]).to_numpy()  # noqa: E731
    assert (width(a_many) < width(a_few)).all()
    pd.testing.assert_frame_equal(aggregate_estimates(few), a_few)  # fixed random state
    assert np.isnan(bootstrap_ci((np.array([5.0]),), iqm)[0])  # one run: no interval


def test_report_files_and_figures(store, tmp_path):
    uri, client, exp = store
    fill_known(client, exp)
    folder = build_report(client, uri, "known", None, tmp_path / "reports")
    page = (folder / "report.md").read_text()
    for name in [
        "success_rate_per_round.png",
        "mean_score_per_round.png",
        "score_boxplot_per_round.png",
        "score_distribution.png",
        "mean_learning_curve.png",
        "mean_learning_curve_by_env_step.png",
        "learning_curves_cartpole_paper.png",
        "final_score_aggregates.png",
        "performance_profile.png",
    ]:
        image = mpimg.imread(folder / name)
        assert image.std() > 0.01, f"{name} is blank"
        assert f"]({name})" in page
    assert (folder / "report.html").read_text().count("<img") >= 9
    assert pd.read_csv(folder / "summary.csv")["seeds"].tolist() == [4]
    assert "## Replication of the seed paper" in page
    # one bar per round (seed) in each variant's panel
    s = analyse(load_study(client, "known", tracking_uri=uri))
    fig = figures.success_rate_bars(s.per_run, figures.palette(s.labels))
    assert [len(ax.patches) for ax in fig.axes] == [len(SCORES)]
    heights = [p.get_height() for p in fig.axes[0].patches]
    assert heights == pytest.approx([50.0, 25.0, 0.0, 100.0])


def test_running_failed_and_incomplete_runs_are_listed_and_left_out(store, tmp_path, capsys):
    uri, client, exp = store
    fill_known(client, exp, "mixed")
    log_run(client, exp, "mixed", "+experiment=cartpole_paper", 10, [500, 500], 500.0, status="RUNNING")
    log_run(client, exp, "mixed", "+experiment=cartpole_paper", 11, [500], None, "FAILED", "non-finite loss")
    log_run(client, exp, "mixed", "+experiment=cartpole_paper", 12, None, 500.0)  # no per-episode scores
    log_run(client, exp, "mixed", "+experiment=cartpole_paper", 13, [500, 500], None)  # no final eval
    newer = log_run(client, exp, "mixed", "+experiment=cartpole_paper", 3, [500, 10], 100.0)  # seed 3 again
    data = load_study(client, "mixed", tracking_uri=uri)
    assert data.runs.set_index("seed").loc[3, "run_id"] == newer  # the newest run of a seed counts
    assert data.left_out["reason"].str.contains("superseded").sum() == 1
    assert set(data.episodes[data.episodes["seed"] == 3]["score"]) == {500, 10}
    left = data.left_out.set_index("seed")
    assert left.loc[10, "status"] == "RUNNING"
    assert left.loc[11, "status"] == "FAILED" and left.loc[11, "reason"] == "non-finite loss"
    assert "no episode/return metric" in left.loc[12, "reason"]
    assert sorted(data.runs["seed"]) == [0, 1, 2, 3, 13]
    assert any("final greedy evaluation" in n for n in data.notes)
    s = analyse(data)
    # finals 100, 200, 300 and the newer seed 3's 100 (seed 13 has none): IQM of 100, 100, 200, 300
    assert s.table.iloc[0]["final eval IQM [95% CI]"].startswith("150.0 [")
    folder = build_report(client, uri, "mixed", None, tmp_path / "reports")
    page = (folder / "report.md").read_text()
    assert "Left out (4 run(s))" in page and "non-finite loss" in page
    assert "left out test/seed10 (RUNNING)" in capsys.readouterr().out


def test_clear_errors_for_a_missing_store_study_or_experiment(store, tmp_path, capsys):
    uri, client, exp = store
    missing = tmp_path / "nowhere" / "mlflow.db"
    with pytest.raises(ReportError, match="no MLflow store at .*nowhere"):
        open_store(f"sqlite:///{missing}")
    assert not missing.exists()  # not created by asking
    assert main(["--store", f"sqlite:///{missing}", "--out", str(tmp_path / "r")]) == 2
    assert "train first" in capsys.readouterr().err
    assert main(["--store", uri, "--out", str(tmp_path / "r")]) == 2  # a store with no runs
    assert "no dqnrepro runs" in capsys.readouterr().err
    fill_known(client, exp, "paper10")
    with pytest.raises(ReportError, match="no runs of study 'other'.*paper10"):
        load_study(client, "other")
    with pytest.raises(ReportError, match="no experiment 'atari'.*cartpole_paper"):
        load_study(client, "paper10", experiment="atari")
    only_running = "stillrunning"
    log_run(client, exp, only_running, "v", 0, [1, 2], 3.0, status="RUNNING")
    with pytest.raises(ReportError, match="no finished dqnrepro runs.*RUNNING"):
        load_study(client, only_running)
    assert main(["--store", uri, "--study", "paper10", "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "paper10" / "report.html").is_file()


def test_two_real_variants_end_to_end(train, store_uri, tmp_path):
    from conftest import SMOKE

    study = "report-e2e"
    train([*SMOKE, "+experiment=cartpole_corrected", "num_seeds=2"], study=study)
    train([*SMOKE, "+experiment=cartpole_corrected", "num_seeds=2", "optimizer.lr=0.01"], study=study)
    assert main(["--store", store_uri, "--study", study, "--out", str(tmp_path / "reports")]) == 0
    summary = pd.read_csv(tmp_path / "reports" / study / "summary.csv")
    # the overrides both variants share (the smoke budget) are said once, not in every name
    assert summary["variant"].tolist() == ["cartpole_corrected", "cartpole_corrected optimizer.lr=0.01"]
    assert summary["seeds"].tolist() == [2, 2]
    imp = pd.read_csv(tmp_path / "reports" / study / "probability_of_improvement.csv")
    assert len(imp) == 2 and imp["P(X > Y)"].sum() == pytest.approx(1.0)
    page = (tmp_path / "reports" / study / "report.md").read_text()
    assert "Overrides shared by every variant" in page and "budget.env_steps=300" in page
    assert "Replication" not in page  # no cartpole_paper runs in this study


def test_a_study_name_is_never_a_path_and_text_from_the_store_is_shown_as_text(store, tmp_path, capsys):
    uri, client, exp = store
    (tmp_path / "summary.csv").write_text("the user's own file")
    for study in ("..", ".", "../elsewhere", "a/b"):
        assert main(["--store", uri, "--study", study, "--out", str(tmp_path / "r")]) == 2
        assert "must be a study name, not a path" in capsys.readouterr().err
    assert (tmp_path / "summary.csv").read_text() == "the user's own file"
    hostile = "</title><script>alert(1)</script>"
    for seed, scores in SCORES.items():
        log_run(client, exp, hostile, "<img src=x onerror=alert(2)>", seed, scores, FINALS[seed])
    folder = build_report(client, uri, hostile, None, tmp_path / "r")
    assert folder.parent == tmp_path / "r"
    page = (folder / "report.html").read_text()
    assert "<script>" not in page and "<img src=x" not in page
    assert "&lt;/title&gt;&lt;script&gt;" in page and "&lt;img src=x onerror=alert(2)&gt;" in page


def test_make_report_reads_the_store_training_used(store, tmp_path):
    """`MLFLOW_TRACKING_URI=<store> make report` finds the study there; an explicit STORE= wins."""
    import os
    import subprocess

    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["make", "-q", "install"], cwd=root, capture_output=True).returncode != 0:
        pytest.skip("the virtualenv is not built by `make install` here; `make test` builds it")
    uri, client, exp = store
    fill_known(client, exp, "elsewhere")
    env = {**os.environ, "MLFLOW_TRACKING_URI": uri}
    reports = tmp_path / "reports"
    done = subprocess.run(
        ["make", "-s", "report", "STUDY=elsewhere", f"REPORTS={reports}"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert uri in (reports / "elsewhere" / "report.md").read_text()
    other = f"sqlite:///{tmp_path / 'other' / 'mlflow.db'}"
    done = subprocess.run(
        ["make", "-s", "report", "STUDY=elsewhere", f"REPORTS={reports}", f"STORE={other}"],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
    )
    assert done.returncode != 0 and "no MLflow store" in done.stderr and "other" in done.stderr


def test_the_score_axis_covers_negative_returns():
    from analysis.study import score_range

    acrobot = pd.DataFrame({"final_eval": [-500.0, -80.0, np.nan], "success_score": [-100.0] * 3})
    assert score_range(acrobot) == (-500.0, -80.0)  # the best final eval is above the threshold
    cartpole = pd.DataFrame({"final_eval": [9.0, 500.0], "success_score": [500.0, 500.0]})
    assert score_range(cartpole) == (0.0, 500.0)


def test_time_to_solve_columns_on_hand_worked_numbers():
    # four seeds, three solved (final eval >= 475): the time to solve over those three, the fourth
    # counted apart; what a solved seed cost is every seed's core seconds over the three
    runs = pd.DataFrame(
        {
            "final_eval": [500.0, 480.0, 300.0, 500.0],
            "solved_score": 475.0,
            "time_to_solve_env_steps": [1000.0, 3000.0, np.nan, 2000.0],
            "time_to_solve_core_s": [5.0, 15.0, np.nan, 10.0],
            "core_s": [10.0, 30.0, 50.0, 20.0],
        }
    )
    columns = time_to_solve_columns(runs)
    assert columns["time to solve, env steps: median [IQR]"] == "2000 [1500, 2500] (1/4 never solved)"
    assert columns["time to solve, core s: median [IQR]"] == "10.0 [7.5, 12.5]"
    assert columns["core s per solved seed"] == "36.7"  # 110 / 3
    none = time_to_solve_columns(runs.assign(final_eval=0.0))
    assert none["time to solve, env steps: median [IQR]"] == "n/a (4/4 never solved)"
    # runs from before core seconds were logged: no cost per solved seed rather than a wrong one
    assert time_to_solve_columns(runs.assign(core_s=np.nan))["core s per solved seed"] == "n/a"


def _report_of(folder: Path) -> tuple[str, str]:
    return (folder / "report.md").read_text(), (folder / "report.html").read_text()


def test_links_and_images_from_the_store_are_inert(store, tmp_path):
    """Markdown in names (an experiment, a variant) makes no live link or image: the HTML's only images
    are the report's own files, it has no links, and report.md escapes what would form one."""
    import re

    uri, client, _ = store
    hostile_exp = client.create_experiment("[click me](javascript:alert(1))")
    for seed, scores in SCORES.items():
        variant = "![x](https://tracker.invalid/p.png) <https://tracker.invalid/q> [y][1]"
        log_run(client, hostile_exp, "links", variant, seed, scores, FINALS[seed])
    folder = build_report(client, uri, "links", None, tmp_path / "r")
    page, html = _report_of(folder)
    assert "<a " not in html and "href" not in html
    images = re.findall(r'<img [^>]*src="([^"]*)"', html)
    assert images and all((folder / src).is_file() for src in images)
    assert "javascript:" in html and "tracker.invalid" in html  # shown, as text
    assert "](javascript:" not in page.replace("\\]", "")  # escaped in the Markdown too


def test_distinct_study_names_get_distinct_folders_and_any_name_is_found(store, tmp_path):
    uri, client, exp = store
    names = ["my study", "my_study", "o'brien", 'it\'s "both"', "it_s _both_"]
    for n, study in enumerate(names):  # each study a different number of seeds: its own runs only
        for seed in range(n + 2):
            log_run(client, exp, study, "v", seed, SCORES[seed % 4], FINALS[seed % 4])
    folders = [build_report(client, uri, study, None, tmp_path / "r") for study in names]
    assert len(set(folders)) == len(names)
    assert folders[1] == tmp_path / "r" / "my_study"  # a name that is already a folder name stays as it is
    for n, folder in enumerate(folders):
        assert len(pd.read_csv(folder / "per_run.csv")) == n + 2, names[n]


def test_one_studys_failure_does_not_stop_the_others(store, tmp_path, capsys):
    uri, client, exp = store
    fill_known(client, exp, "first")
    fill_known(client, exp, "second")
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "first").write_text("a file where the study's folder would go")
    assert main(["--store", uri, "--out", str(tmp_path / "r"), "--by", "launch"]) == 1
    assert "report: study 'first' failed (FileExistsError" in capsys.readouterr().err
    assert (tmp_path / "r" / "second" / "report.html").is_file()
    assert (tmp_path / "r" / "first").read_text() == "a file where the study's folder would go"


def test_a_store_that_is_not_one_is_refused_untouched(tmp_path, capsys, monkeypatch):
    import socket
    import sqlite3

    text, empty, foreign = tmp_path / "notes.txt", tmp_path / "empty.db", tmp_path / "app.db"
    text.write_text("my notes\n")
    empty.write_bytes(b"")
    with sqlite3.connect(foreign) as con:
        con.execute("CREATE TABLE customers (name TEXT)")
    before = {p: p.read_bytes() for p in (text, empty, foreign)}
    cases = [
        (text, r"is not an SQLite database \(it starts with b'my notes'\)"),
        (empty, r"is an empty file, not an MLflow store"),
        (foreign, r"is an SQLite database but not an MLflow store \(its tables: customers\)"),
    ]
    for path, message in cases:
        assert main(["--store", f"sqlite:///{path}", "--out", str(tmp_path / "r")]) == 2
        assert re.search(message, capsys.readouterr().err), path
    assert {p: p.read_bytes() for p in before} == before
    assert main(["--store", str(tmp_path / "no-folder"), "--out", str(tmp_path / "r")]) == 2
    assert "no MLflow file store there" in capsys.readouterr().err and not (tmp_path / "no-folder").exists()
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)  # connections wait in the backlog, never answered
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "2")
    started = time.monotonic()
    try:
        assert main(["--store", f"http://u:s3cret@127.0.0.1:{silent.getsockname()[1]}"]) == 2
    finally:
        silent.close()
    err = capsys.readouterr().err
    assert time.monotonic() - started < 30 and "cannot read the MLflow store http://127.0.0.1" in err
    assert "s3cret" not in err
    assert not (tmp_path / "r").exists()


def test_the_page_leads_with_the_verdict_and_no_interval_is_drawn_from_two_rounds(store, tmp_path, capsys):
    uri, client, exp = store
    for seed in (0, 1):  # two rounds of a study, and a smoke check that is no result
        log_run(client, exp, "two", "+experiment=cartpole_paper", seed, SCORES[seed], FINALS[seed])
    smoke = log_run(client, exp, "two", "+experiment=cartpole_paper smoke=true", 2, SCORES[3], 500.0)
    client.set_tag(smoke, "smoke", "true")
    client.set_tag(log_run(client, exp, "only-smoke", "smoke=true", 0, [5.0], 9.0), "smoke", "true")
    assert (
        main(["--store", uri, "--out", str(tmp_path / "reports"), "--by", "launch"]) == 0
    )  # smoke-only: none
    said = capsys.readouterr().out
    assert "only-smoke" not in said and not (tmp_path / "reports" / "only-smoke").exists()
    assert f"-> {tmp_path / 'reports' / 'two' / 'report.html'}" in said
    tables = [
        line for line in said.splitlines() if str(tmp_path) not in line
    ]  # paths are as long as they are
    assert all(len(line) <= 100 for line in tables), max(tables, key=len)
    page = (tmp_path / "reports" / "two" / "report.md").read_text()
    headings = re.findall(r"^## (.+)$", page, flags=re.M)
    assert headings[:2] == ["Verdict", "Summary per variant"], headings
    verdict = page.split("## Verdict")[1].split("## ")[0]
    assert r"0/2 \[0, 66\]%" in verdict and r"150.0 \[n too small\]" in verdict  # IQM of 100 and 200, n = 2
    assert "a smoke=true check, never a result" in page  # left out, and said so
    assert "*training* episodes" in page


def test_make_report_by_default_is_one_report_per_experiment_its_launches_as_variants(
    store, tmp_path, capsys
):
    uri, client, exp = store
    for study, variant in (
        ("launch-1", "+experiment=cartpole_paper"),
        ("launch-2", "+experiment=cartpole_paper agent.gamma=0.9"),
    ):
        for seed in (0, 1, 2):
            log_run(client, exp, study, variant, seed, SCORES[seed], FINALS[seed])
    assert main(["--store", uri, "--out", str(tmp_path / "reports")]) == 0
    assert sorted(p.name for p in (tmp_path / "reports").iterdir()) == ["cartpole_paper"]  # one, not two
    summary = pd.read_csv(tmp_path / "reports" / "cartpole_paper" / "summary.csv")
    assert len(summary) == 2 and set(summary["seeds"]) == {3}  # each launch's settings a variant
    assert main(["--store", uri, "--out", str(tmp_path / "per-launch"), "--by", "launch"]) == 0
    assert sorted(p.name for p in (tmp_path / "per-launch").iterdir()) == ["launch-1", "launch-2"]
