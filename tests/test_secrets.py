"""Secrets written nowhere: a store's user and password leave the command line and the environment's
store URI before anything reads them (``uris.credentials_to_environment``: into MLflow's own
MLFLOW_TRACKING_USERNAME / _PASSWORD), so no line printed, no file of the job (train.log, Hydra's
.hydra/*.yaml) and nothing logged to the store holds them; a config file that holds them, and a value that
reads the environment (${oc.env:...}), are refused before anything is written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from mlflow.tracking import MlflowClient

from conftest import subprocess_env

SECRET = "s3cr3t-Pa55"


def _everything_written(folder: Path) -> str:
    return "\n".join(
        p.read_text(errors="replace") for p in folder.rglob("*") if p.is_file() and p.stat().st_size < 5e6
    )


def _store_texts(url: str) -> str:
    client = MlflowClient(url)
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    return repr([(r.data.params, r.data.tags) for r in runs])


def test_a_password_in_the_store_uri_is_printed_saved_and_logged_nowhere(tmp_path, shared_mlflow_server):
    mlflow_server = shared_mlflow_server.url
    authed = mlflow_server.replace("http://", f"http://alice:{SECRET}@")
    for name, how, env in (
        ("argv", [f"tracking_uri={authed}"], {}),
        ("quoted", [f"tracking_uri='{authed}'"], {}),
        ("environment", [], {"MLFLOW_TRACKING_URI": authed}),
    ):
        out = tmp_path / name
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "dqnrepro.train",
                "+experiment=cartpole",
                "smoke=true",
                f"output_dir={out}",
                *how,
            ],
            cwd=tmp_path,
            env=subprocess_env(**env),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert (
            "View run" in done.stdout + done.stderr or "MLflow store" in done.stdout
        )  # it did print its store
        assert SECRET not in done.stdout + done.stderr, name
    hydra_files = list(tmp_path.rglob(".hydra/overrides.yaml"))  # in each job's own folder
    assert len(hydra_files) == 3 and len(list(tmp_path.rglob("train.log"))) == 3
    assert "tracking_uri" in hydra_files[0].read_text() + hydra_files[1].read_text()  # it was recorded, bare
    assert SECRET not in _everything_written(tmp_path)  # the jobs' folders, Hydra's
    assert SECRET not in _everything_written(shared_mlflow_server.folder)  # the server's own files
    assert SECRET not in _store_texts(mlflow_server)
    assert len(MlflowClient(mlflow_server).search_experiments()) >= 1  # the runs did reach the server


def test_a_password_in_a_config_file_and_a_value_read_from_the_environment_are_refused(tmp_path):
    presets = tmp_path / "conf" / "experiment"
    presets.mkdir(parents=True)
    (presets / "mine.yaml").write_text(
        f"# @package _global_\ntracking_uri: http://alice:{SECRET}@127.0.0.1:9\n"
    )
    work = tmp_path / "work"
    work.mkdir()
    for args, said in (
        ([f"--config-dir={tmp_path / 'conf'}", "+experiment=mine", "smoke=true"], "MLFLOW_TRACKING_PASSWORD"),
        (["+experiment=cartpole", "smoke=true", "study=s-${oc.env:SECRET_TOKEN}"], "oc.env"),
        (["+experiment=cartpole", "smoke=true", "agent.gamma=${oc.decode:'0.5'}"], "oc.decode"),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "dqnrepro.train", *args],
            cwd=work,
            env=subprocess_env(SECRET_TOKEN=SECRET),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 2 and said in done.stderr, done.stderr[-1500:]
        assert SECRET not in done.stdout + done.stderr
        assert list(work.iterdir()) == []  # nothing written
