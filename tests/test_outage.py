"""A tracking server that goes away mid-run: training goes on and no metric point is lost.

A real ``mlflow server`` on 127.0.0.1 is stopped while a real training logs to it, then started again
on the same port and store (or never again: the points then wait in a file that imports them).
"""

from __future__ import annotations

import subprocess
import sys
import time

from mlflow.tracking import MlflowClient

from conftest import MlflowServer, subprocess_env

# env steps: a run that outlives the outage it meets (learning, and train/loss, start at env step 1000)
COMES_BACK, NEVER_BACK = 12_000, 6_000
COMMON = [
    "+experiment=cartpole_corrected",
    "logging.train_every_env_steps=200",
    "logging.flush_every_s=0.5",
    "logging.progress=false",
    "checkpoint.every_env_steps=null",
    "eval.episodes=2",
]


def _start_training(server: MlflowServer, tmp_path, *args: str, budget: int = 16_000) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dqnrepro.train", *COMMON, f"budget.env_steps={budget}",
         f"tracking_uri={server.url}", f"output_dir={tmp_path / 'out'}", *args],
        cwd=tmp_path, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _wait_for_metrics(client: MlflowClient, proc: subprocess.Popen) -> str:
    deadline = time.time() + 120
    while time.time() < deadline:
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        experiment = client.get_experiment_by_name("cartpole_corrected")
        runs = client.search_runs([experiment.experiment_id]) if experiment else []
        if runs and client.get_metric_history(runs[0].info.run_id, "episode/return"):
            return runs[0].info.run_id
        time.sleep(0.2)
    raise AssertionError("the run never logged")


def _assert_complete(client: MlflowClient, run_id: str, budget: int) -> int:
    run = client.get_run(run_id)
    assert run.info.status == "FINISHED"
    assert run.data.metrics["summary/env_steps"] == budget
    loss_steps = [m.step for m in client.get_metric_history(run_id, "train/loss")]
    assert sorted(loss_steps) == list(range(1000, budget + 1, 200))  # every window once (updates from 1000)
    episodes = sorted(m.step for m in client.get_metric_history(run_id, "episode/return"))
    assert episodes == list(range(int(run.data.metrics["summary/episodes"])))
    return len(loss_steps) + len(episodes)


def _import(unsent) -> None:
    imported = subprocess.run(
        [sys.executable, "-m", "dqnrepro.tracking", "import", str(unsent)],
        env=subprocess_env(), capture_output=True, text=True,
    )  # fmt: skip
    assert imported.returncode == 0, imported.stderr[-2000:]
    assert "import: run " in imported.stdout  # it says what it changes


def test_metrics_survive_a_server_that_stops_and_comes_back(tmp_path):
    server = MlflowServer(tmp_path).start()
    try:
        proc = _start_training(server, tmp_path, budget=COMES_BACK)
        client = MlflowClient(server.url)
        run_id = _wait_for_metrics(client, proc)
        server.stop()
        time.sleep(3)  # training goes on without it: six flushes fail meanwhile
        assert proc.poll() is None
        server.start()
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, out[-3000:]
        assert "tracking server unreachable" in out and "tracking server back after" in out
        points = _assert_complete(client, run_id, COMES_BACK)
        print(f"{points} train/loss and episode/return points, none lost")
    finally:
        server.stop()


def test_metrics_of_a_server_that_never_comes_back_wait_in_a_file(tmp_path):
    server = MlflowServer(tmp_path).start()
    try:
        proc = _start_training(server, tmp_path, "logging.server_wait_s=2", budget=NEVER_BACK)
        client = MlflowClient(server.url)
        run_id = _wait_for_metrics(client, proc)
        server.stop()
        out, _ = proc.communicate(timeout=600)
        assert proc.returncode == 0, out[-3000:]
        unsent = tmp_path / "out" / "unsent.json"
        assert "did not come back" in out and f"python -m dqnrepro.tracking import {unsent}" in out
        server.start()
        _import(unsent)
        _assert_complete(client, run_id, NEVER_BACK)
        assert client.list_artifacts(run_id, "")  # the artifacts that waited went too
        assert client.get_run(run_id).data.tags["checkpoint"].endswith("seed0/checkpoint.pt")  # and tags
    finally:
        server.stop()


def test_a_stop_signal_while_the_server_is_away_saves_what_waits_at_once(tmp_path):
    import signal

    import torch

    server = MlflowServer(tmp_path).start()
    try:
        # a wait far longer than the test: the signal must cut it short
        proc = _start_training(server, tmp_path, "logging.server_wait_s=3600")
        client = MlflowClient(server.url)
        run_id = _wait_for_metrics(client, proc)
        server.stop()
        time.sleep(4)  # episodes end meanwhile; their points wait in memory
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)
        assert proc.returncode == 128 + signal.SIGINT, out[-3000:]
        unsent = tmp_path / "out" / "unsent.json"
        assert "did not come back" in out and unsent.is_file()
        server.start()
        _import(unsent)
        run = client.get_run(run_id)
        assert run.info.status == "KILLED" and "stopped by SIGINT" in run.data.tags["status_reason"]
        episodes = sorted(m.step for m in client.get_metric_history(run_id, "episode/return"))
        history = torch.load(tmp_path / "out" / "checkpoint.pt", weights_only=True)["history"][0]
        assert episodes == list(range(len(history)))  # every episode up to the stop, none lost
    finally:
        server.stop()


def test_a_server_lost_while_the_runs_start_leaves_none_running(tmp_path):
    server = MlflowServer(tmp_path).start()
    try:
        proc = _start_training(server, tmp_path, "num_seeds=100", "replay.capacity=1000")
        client = MlflowClient(server.url)
        deadline = time.time() + 120
        while not (time.time() > deadline or proc.poll() is not None):
            experiment = client.get_experiment_by_name("cartpole_corrected")
            if experiment and client.search_runs([experiment.experiment_id], max_results=1):
                break  # the first runs exist: the server goes away while the others are being created
            time.sleep(0.02)
        server.stop()  # SIGTERM to its process group: its listening socket closes at once
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 2, out[-3000:]
        assert "cannot be reached (starting run" in out and "are marked FAILED in" in out, out[-3000:]
        server.start()
        _import(tmp_path / "out" / "unsent.json")
        runs = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
        assert 0 < len(runs) < 100 and {r.info.status for r in runs} == {"FAILED"}
        assert all("while the job's runs were being started" in r.data.tags["status_reason"] for r in runs)
    finally:
        server.stop()
