"""Nothing lost: a job killed (SIGKILL) or stopped (SIGTERM) and resumed is the job that would have been.

Real processes, real signals, a real SQLite MLflow store: run A trains without interruption; run B is
killed at a random step and resumed; B's weights equal A's bit for bit and B's metric history holds
every step exactly once, with A's values.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
from mlflow.tracking import MlflowClient

from conftest import SMOKE, subprocess_env
from dqnrepro.checkpoint import load_checkpoint

BUDGET = 4000
COMMON = [
    "+experiment=cartpole_corrected",
    f"budget.env_steps={BUDGET}",
    "num_seeds=2",
    "checkpoint.every_env_steps=500",
    "logging.train_every_env_steps=250",
    "logging.flush_every_s=0.5",  # points flushed between checkpoints: a resume must not log them twice
    "logging.progress=false",
    "eval.episodes=3",
]
# the clock's, not the agent's: steps compared, not values
TIMING = (
    "train/sps",
    "summary/wall_time_s",
    "summary/env_steps_per_s",
    "summary/core_s",
    "summary/time_to_solve_wall_s",
    "summary/time_to_solve_core_s",
)


def _train(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dqnrepro.train", *COMMON, *args],
        cwd=cwd,
        env=subprocess_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", *COMMON, *args],
        cwd=cwd,
        env=subprocess_env(),
        capture_output=True,
        text=True,
    )


def _finish(proc: subprocess.Popen, expect: int = 0) -> str:
    out, _ = proc.communicate(timeout=600)
    assert proc.returncode == expect, out[-3000:]
    return out


def _wait_for_checkpoint(meta: Path, at_least: int, proc: subprocess.Popen) -> None:
    deadline = time.time() + 300
    while time.time() < deadline:
        if meta.is_file() and json.loads(meta.read_text())["env_step"] >= at_least:
            return
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        time.sleep(0.05)
    raise AssertionError("no checkpoint appeared")


def _runs(client: MlflowClient, study: str):
    experiment = client.get_experiment_by_name("cartpole_corrected")
    runs = client.search_runs([experiment.experiment_id], f"tags.study = '{study}'")
    return {r.data.tags["seed"]: r for r in runs}


def _histories(client: MlflowClient, run) -> dict[str, list[tuple[int, float]]]:
    return {
        key: sorted((m.step, m.value) for m in client.get_metric_history(run.info.run_id, key))
        for key in run.data.metrics
    }


def test_a_job_killed_at_a_random_step_and_resumed_equals_the_uninterrupted_job(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    a = _train([f"tracking_uri={uri}", f"output_dir={tmp_path / 'A'}", "study=A"], tmp_path)
    _finish(a)
    b = _train([f"tracking_uri={uri}", f"output_dir={tmp_path / 'B'}", "study=B"], tmp_path)
    _wait_for_checkpoint(tmp_path / "B" / "checkpoint.json", 1500, b)  # learning started at 1000
    time.sleep(random.uniform(0.0, 1.0))  # somewhere between two checkpoints, mid-flush or not
    b.send_signal(signal.SIGKILL)
    b.communicate()
    killed_after = json.loads((tmp_path / "B" / "checkpoint.json").read_text())["env_step"]
    assert 1500 <= killed_after < BUDGET
    client = MlflowClient(uri)
    b_runs = _runs(client, "B")
    assert {r.info.status for r in b_runs.values()} == {"RUNNING"}  # SIGKILL: nobody could say otherwise
    print(f"B killed after its checkpoint at env step {killed_after}")

    resumed = _train([f"tracking_uri={uri}", f"resume={b_runs['0'].info.run_id}"], tmp_path)  # by run id
    out = _finish(resumed)
    assert f"resumed {tmp_path / 'B' / 'checkpoint.pt'} at env step {killed_after}" in out

    a_runs, b_runs = _runs(client, "A"), _runs(client, "B")
    for seed in ("0", "1"):
        assert b_runs[seed].info.status == "FINISHED"
        assert b_runs[seed].data.tags["resumed_at_env_step"] == str(killed_after)
        policy_a = torch.load(tmp_path / "A" / f"seed{seed}" / "policy.pt", weights_only=True)["online"]
        policy_b = torch.load(tmp_path / "B" / f"seed{seed}" / "policy.pt", weights_only=True)["online"]
        for name in policy_a:
            assert torch.equal(policy_a[name], policy_b[name]), name  # the same weights, bit for bit
        hist_a, hist_b = _histories(client, a_runs[seed]), _histories(client, b_runs[seed])
        assert set(hist_a) == set(hist_b)
        points = 0
        for key, points_b in hist_b.items():
            steps = [s for s, _ in points_b]
            assert len(steps) == len(set(steps)), f"{key}: a step logged twice"
            if key in TIMING:
                assert steps == [s for s, _ in hist_a[key]], key
            else:
                assert points_b == hist_a[key], key
            points += len(points_b)
        assert len(hist_b["episode/return"]) == b_runs[seed].data.metrics["summary/episodes"]
        print(f"seed {seed}: {points} metric points, every one once and equal to the uninterrupted run's")


RUN_DIR = (
    "hydra.run.dir=runs/${experiment_name}/${now:%H-%M-%S-%f}"  # resume=auto searches runs/cartpole_corrected
)


def test_sigterm_checkpoints_marks_killed_and_resume_auto_finishes(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    b = _train([f"tracking_uri={uri}", "study=T", RUN_DIR], tmp_path)  # Hydra's folder, not output_dir
    [meta] = _wait_for_glob(tmp_path, "runs/cartpole_corrected/*/checkpoint.json", b)
    _wait_for_checkpoint(meta, 1000, b)
    b.send_signal(signal.SIGTERM)
    out = _finish(b, expect=128 + signal.SIGTERM)
    assert "SIGTERM: stopped; resume with resume=" in out
    state = json.loads(meta.read_text())
    assert not state["finished"] and state["env_step"] > 1000  # written at the stop, not the last period
    client = MlflowClient(uri)
    runs = _runs(client, "T")
    for run in runs.values():
        assert run.info.status == "KILLED"
        assert "stopped by SIGTERM" in run.data.tags["status_reason"]
        assert "resume with resume=" in run.data.tags["status_reason"]
    payload = load_checkpoint(meta.with_suffix(".pt"))  # plain tensors and numbers: weights_only loads it
    assert payload["env_step"] == state["env_step"] and payload["replay"]["size"] == state["env_step"]

    # a checkpoint of another config is refused, naming the keys that differ
    refused = _cli(
        [f"tracking_uri={uri}", "optimizer.lr=0.01", f"resume={meta.with_suffix('.pt')}"], tmp_path
    )
    assert refused.returncode == 2
    assert (
        "different config" in refused.stderr and "optimizer.lr: checkpoint 0.0005, now 0.01" in refused.stderr
    )

    # a newer candidate that is damaged (or someone else's) is passed over, not a dead end
    stray = tmp_path / "runs" / "cartpole_corrected" / "stray"
    stray.mkdir()
    (stray / "checkpoint.json").write_text(meta.read_text())
    (stray / "checkpoint.pt").write_bytes(b"not a checkpoint")
    out = _finish(_train([f"tracking_uri={uri}", "resume=auto", RUN_DIR], tmp_path))
    assert f"resume=auto passes over {stray / 'checkpoint.pt'}" in out
    assert f"resumed {meta.with_suffix('.pt')} at env step {state['env_step']}" in out
    for run in _runs(client, "T").values():
        run = client.get_run(run.info.run_id)
        assert run.info.status == "FINISHED" and run.data.metrics["summary/env_steps"] == BUDGET
        steps = [m.step for m in client.get_metric_history(run.info.run_id, "train/loss")]
        assert steps == list(range(1000, BUDGET + 1, 250))  # every logging window once
    assert json.loads(meta.read_text())["finished"]
    again = _cli([f"tracking_uri={uri}", f"resume={meta.with_suffix('.pt')}"], tmp_path)
    assert again.returncode == 2 and "already finished" in again.stderr


def _wait_for_glob(root: Path, pattern: str, proc: subprocess.Popen) -> list[Path]:
    deadline = time.time() + 300
    while time.time() < deadline:
        found = list(root.glob(pattern))
        if found:
            return found
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        time.sleep(0.05)
    raise AssertionError(f"nothing matched {pattern}")


def test_a_diverging_agent_fails_alone_and_keeps_its_last_good_checkpoint(train, client):
    result = train(
        [
            "+experiment=cartpole_corrected",
            "num_seeds=3",
            "budget.env_steps=3000",
            "checkpoint.every_env_steps=1000",
            "logging.train_every_env_steps=500",
            "debug.nan_weights_at_env_step=1700",  # agent 1's weights become NaN: its loss follows
            "debug.nan_agent=1",
            "eval.episodes=2",
        ]
    )
    assert [a.seed for a in result.agents] == [0, 2] and list(result.failed) == [1]
    runs = {
        r.data.tags["seed"]: r
        for r in client.search_runs([result.experiment_id], f"tags.study = '{result.study}'")
    }
    failed = runs["1"]
    assert failed.info.status == "FAILED" and "non-finite" in failed.data.tags["status_reason"]
    assert failed.data.tags["failed_at_env_step"] == "2000"  # the first logging window after the NaN
    assert runs["0"].info.status == runs["2"].info.status == "FINISHED"
    last_good = load_checkpoint(Path(failed.data.tags["last_good_checkpoint"]))
    assert last_good["env_step"] == 1000
    row = last_good["live"].tolist().index(1)
    assert torch.isfinite(last_good["learner"]["online"][row]).all()  # agent 1 before it diverged


def test_divergence_on_its_own_cadence_does_not_depend_on_the_logging_window(train, client):
    common = [
        "+experiment=cartpole_corrected",
        *SMOKE,
        "budget.env_steps=600",
        "num_seeds=2",
        "debug.nan_weights_at_env_step=350",
        "debug.nan_agent=0",
        "divergence.check_every_env_steps=100",
    ]
    survivors = []
    for window in (50, 300):
        result = train([*common, f"logging.train_every_env_steps={window}"], study=f"cadence-{window}")
        assert list(result.failed) == [0] and [a.seed for a in result.agents] == [1]
        assert result.failed[0] == "non-finite weights by env step 400"  # the first check after the NaN
        [failed] = client.search_runs(
            [result.experiment_id], f"tags.study = 'cadence-{window}' and tags.seed = '0'"
        )
        assert failed.info.status == "FAILED" and failed.data.tags["failed_at_env_step"] == "400"
        survivors.append(result.agents[0].episode_returns)
    np.testing.assert_array_equal(*survivors)  # the other agent never noticed
