"""Sweeps on the cluster launchers, run locally: Submitit's local executor and a local Ray instance."""

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from conftest import SMOKE, subprocess_env


def _two_seed_sweep(*launcher_overrides: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "dqnrepro.train",
        "-m",
        "+experiment=cartpole_corrected",
        *SMOKE,
        "seed=0,1",
        *launcher_overrides,
    ]


def _sweep_ok(tmp_path, out):
    assert out.returncode == 0, out.stderr[-3000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
    parent = [r for r in runs if r.data.tags.get("sweep") == "parent"]
    children = [r for r in runs if r.data.tags.get("sweep") != "parent"]
    assert len(parent) == 1 and parent[0].info.status == "FINISHED"
    assert sorted(r.data.tags["seed"] for r in children) == ["0", "1"]
    assert all(r.info.status == "FINISHED" for r in children)
    assert {r.data.tags["mlflow.parentRunId"] for r in children} == {parent[0].info.run_id}
    assert "2 job(s), 1 variant(s), 0 failed" in out.stdout


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None,
    reason="the submitit extra is not installed",
)
def test_submitit_local_launcher_runs_two_jobs(tmp_path):
    cmd = _two_seed_sweep("hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10")
    out = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=subprocess_env())
    _sweep_ok(tmp_path, out)


def _job_process(folder) -> int | None:
    """The pid of the process that runs a submitit job launched from ``folder``."""
    for proc in Path("/proc").iterdir():
        try:
            cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError):
            continue
        if "submitit.core._submit" in cmdline and str(folder) in cmdline:
            return int(proc.name)
    return None


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None,
    reason="the submitit extra is not installed",
)
def test_a_preempted_submitit_job_requeues_and_resumes(tmp_path):
    """SIGUSR2, the signal SLURM (and submitit's local executor) sends before pre-empting a job: the job
    checkpoints, hands the signal to submitit, which requeues it; the requeued job resumes (resume=auto)."""
    cmd = [
        sys.executable, "-m", "dqnrepro.train", "-m", "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=10", "+experiment=cartpole_corrected", "seed=0", "budget.env_steps=6000",
        "checkpoint.every_env_steps=1000", "logging.progress=false", "eval.episodes=2", "resume=auto",
    ]  # fmt: skip
    sweep = subprocess.Popen(
        cmd, cwd=tmp_path, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    deadline = time.time() + 300
    while not list(tmp_path.glob("multirun/cartpole_corrected/*/0/checkpoint.json")):
        assert time.time() < deadline and sweep.poll() is None, sweep.communicate()[0][-3000:]
        time.sleep(0.1)
    pid = _job_process(tmp_path)
    assert pid is not None
    os.kill(pid, signal.SIGUSR2)
    out, _ = sweep.communicate(timeout=600)
    assert sweep.returncode == 0, out[-3000:]
    logs = "".join(
        p.read_text() for p in tmp_path.glob("multirun/cartpole_corrected/*/.submitit/*/*_log.err")
    )
    assert "Caught signal SIGUSR2" in logs and "resumed " in logs
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs(
        [client.get_experiment_by_name("cartpole_corrected").experiment_id], "tags.seed = '0'"
    )
    [run] = runs
    assert run.info.status == "FINISHED" and int(run.data.tags["resumed_at_env_step"]) >= 1000
    assert "status_reason" not in run.data.tags  # the stop's reason went with the resume
    steps = [m.step for m in client.get_metric_history(run.info.run_id, "train/loss")]
    assert steps == list(range(1000, 6001, 1000))  # every logging window once across the requeue


def _loopback_namespace_allowed() -> bool:
    try:
        return subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None,
    reason="the ray extra is not installed",
)
@pytest.mark.skipif(not _loopback_namespace_allowed(), reason="network namespaces are not permitted here")
def test_ray_launcher_runs_two_jobs_inside_a_loopback_only_namespace(tmp_path):
    """Ray listens on every address it finds, so it runs where only the loopback interface exists."""
    ray_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    cmd = _two_seed_sweep("hydra/launcher=ray_local", f"+hydra.launcher.ray.init._temp_dir={ray_dir}")
    try:
        out = subprocess.run(
            ["unshare", "-n", "bash", "-c", "ip link set lo up && " + " ".join(cmd)],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=600,
            env=subprocess_env(RAY_USAGE_STATS_ENABLED="0"),
        )
    finally:
        shutil.rmtree(ray_dir, ignore_errors=True)
    _sweep_ok(tmp_path, out)


@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None,
    reason="the ray extra is not installed",
)
def test_a_ray_sweep_is_refused_where_ray_would_listen_on_more_than_the_loopback(tmp_path):
    from dqnrepro.sweep import network_interfaces

    if network_interfaces() in ([], ["lo"]):
        pytest.skip("this machine has no interface but the loopback: Ray could expose nothing")
    out = subprocess.run(
        _two_seed_sweep("hydra/launcher=ray_local"),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=subprocess_env(RAY_USAGE_STATS_ENABLED="0"),
    )
    assert out.returncode == 2, out.stderr[-2000:]
    assert "listen on every network address" in out.stderr and "ray_accept_exposure=true" in out.stderr
    assert not (tmp_path / "mlflow.db").exists()  # refused before the sweep's store or runs
