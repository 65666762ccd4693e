"""Hydra multirun into MLflow with real parallel processes: nothing lost, runs nested, failures listed."""

import importlib.util
import shutil
import subprocess
import sys

import pytest
from mlflow.tracking import MlflowClient

from conftest import ROOT, SMOKE, subprocess_env, train_cli

LOG_EVERY = 50  # SMOKE's logging.train_every_env_steps
ENV_STEPS = 300


def _multirun(cwd, *overrides, env=None):
    return subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "-m", "+experiment=cartpole_corrected", *SMOKE, *overrides],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        env=env or subprocess_env(),
    )


def _sweep_runs(client):
    """The sweep's parent and its runs: the runs of its study (a shared server holds other tests' too)."""
    experiment = client.get_experiment_by_name("cartpole_corrected")
    runs = client.search_runs([experiment.experiment_id], max_results=1000)
    parents = [r for r in runs if r.data.tags.get("sweep") == "parent"]
    assert len(parents) == 1
    study = parents[0].data.tags["study"]
    return parents[0], [
        r for r in runs if r.data.tags.get("sweep") != "parent" and r.data.tags.get("study") == study
    ]


def _check_every_point(client, runs):
    """Every episode and every training window of every run is in the store, each step once."""
    points = 0
    for run in runs:
        episodes = client.get_metric_history(run.info.run_id, "episode/return")
        assert [m.step for m in episodes] == list(range(int(run.data.metrics["summary/episodes"])))
        epsilon = client.get_metric_history(run.info.run_id, "train/epsilon")
        assert [m.step for m in epsilon] == list(range(LOG_EVERY, ENV_STEPS + 1, LOG_EVERY))
        for key in ("episode/length", "episode/env_step"):
            assert len(client.get_metric_history(run.info.run_id, key)) == len(episodes)
        points += 3 * len(episodes) + len(epsilon)
    return points


@pytest.mark.parametrize("backend", ["sqlite", "server"])
def test_eight_parallel_jobs_lose_nothing(backend, tmp_path, request):
    if backend == "server":
        uri = request.getfixturevalue("mlflow_server")  # the session's: its runs told apart by study
        env = subprocess_env(MLFLOW_TRACKING_URI=uri)
    else:
        uri, env = f"sqlite:///{tmp_path / 'mlflow.db'}", None  # the CLI's default: a fresh mlflow.db in cwd
    seeds = ",".join(str(s) for s in range(8))
    out = _multirun(tmp_path, f"seed={seeds}", "hydra.launcher.n_jobs=4", env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    client = MlflowClient(uri)
    parent, runs = _sweep_runs(client)
    assert len(runs) == 8 and all(r.info.status == "FINISHED" for r in runs)
    assert parent.info.status == "FINISHED" and parent.data.tags["jobs"] == "8"
    study = parent.data.tags["study"]
    assert {r.data.tags["mlflow.parentRunId"] for r in runs} == {parent.info.run_id}
    assert {r.data.tags["study"] for r in runs} == {study}
    assert sorted(int(r.data.tags["hydra.job.num"]) for r in runs) == list(range(8))
    assert sorted(int(r.data.tags["seed"]) for r in runs) == list(range(8))
    assert len({r.data.tags["variant"] for r in runs}) == 1  # seeds of one configuration
    points = _check_every_point(client, runs)
    assert points > 8 * 6
    assert f"sweep {study!r}: 8 job(s), 1 variant(s), 0 failed" in out.stdout
    assert parent.info.run_id in out.stdout
    print(f"{backend}: 8 jobs, {points} metric points verified")


def test_a_failing_job_is_failed_in_mlflow_and_listed_while_the_others_finish(tmp_path):
    out = _multirun(tmp_path, "optimizer.lr=1e-3,5e-4,3e-4,1e30", "hydra.launcher.n_jobs=2")
    assert out.returncode == 1  # the sweep ran to its end, then says that something failed
    assert "4 job(s), 4 variant(s), 1 failed" in out.stdout
    assert "FAILED job 3" in out.stdout and "optimizer.lr=1e+30" in out.stdout
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    parent, runs = _sweep_runs(client)
    by_status = sorted(r.info.status for r in runs)
    assert by_status == ["FAILED", "FINISHED", "FINISHED", "FINISHED"]
    failed = next(r for r in runs if r.info.status == "FAILED")
    assert failed.data.tags["status_reason"].startswith("non-finite loss")
    assert "optimizer.lr=1e+30" in failed.data.tags["variant"]
    assert parent.data.tags["failed_jobs"] == "1"
    # runs you can find: each child named by what sets its job apart, the parent carrying the sweep
    names = sorted(r.info.run_name for r in runs)
    assert len(set(names)) == 4 and all(n.startswith("cartpole_corrected/optimizer.lr=") for n in names)
    assert parent.data.params["optimizer.lr"] == "1e-3,5e-4,3e-4,1e30"
    assert parent.data.params["experiment"] == "cartpole_corrected"
    labels = {parent.data.tags[f"v{i}"] for i in range(4)}
    assert labels == {n.split("/")[1] for n in names}
    finished = [i for i in range(4) if parent.data.tags[f"v{i}"] != "optimizer.lr=1e+30"]
    assert all(f"v{i}/iqm_final_eval" in parent.data.metrics for i in finished)
    assert all(parent.data.metrics[f"v{i}/solved_fraction"] == 0.0 for i in finished)  # 300 steps
    assert "best_iqm_final_eval" in parent.data.metrics
    # each job's train.log holds its log: its start, its agent's end, its result
    logs = sorted(tmp_path.glob("multirun/*/*/*/train.log"))
    assert len(logs) == 4
    first = logs[0].read_text()
    assert "[dqnrepro][INFO] job cartpole_corrected #0 optimizer.lr=" in first
    assert "seed 0 finished at env step 300" in first and "final greedy eval over seeds" in first


@pytest.mark.skipif(
    shutil.which("chromium") is None or importlib.util.find_spec("playwright") is None,
    reason="Debian's chromium or the screenshot extra (playwright) is not installed",
)
def test_ui_screenshot_of_a_sweep_comparison(tmp_path):
    out = _multirun(tmp_path, "seed=0,1", "hydra.launcher.n_jobs=2")
    assert out.returncode == 0, out.stderr[-2000:]
    png = tmp_path / "shot.png"
    shot = subprocess.run(
        [
            sys.executable,
            str(ROOT / "analysis" / "mlflow_ui_screenshot.py"),
            "--store",
            f"sqlite:///{tmp_path / 'mlflow.db'}",
            "--out",
            str(png),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=subprocess_env(),
    )
    assert shot.returncode == 0, shot.stderr[-2000:]
    assert "the runs table of sweep" in shot.stdout
    assert png.stat().st_size > 20_000  # a rendered page, not a blank one


def test_a_sweep_with_one_bad_job_is_refused_before_any_job_trains(tmp_path):
    """Every job is checked as its run will be (``expansion.check_every_job``), once per distinct config:
    job 1's gamma refuses the sweep before job 0 trains, its store exists or any folder is made."""
    done = train_cli(
        [
            "-m",
            "+experiment=cartpole_corrected",
            "smoke=true",
            "seed=range(0,500)",  # 1,000 jobs, two distinct configs: two compositions
            "agent.gamma=0.99,1.5",
        ],
        tmp_path,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert (
        "sweep job #1 (seed=0 agent.gamma=1.5): agent.gamma (1.5) must be in [0, 1]; no job of the sweep "
        "has started" in done.stderr
    ), done.stderr[-2000:]
    assert not list(tmp_path.iterdir())  # no store, no multirun/ folder, no job's folder
