"""What a run leaves in MLflow, read back through MLflow's client: a real SQLite store and a real server."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from conftest import SMOKE, compose_config, subprocess_env, train_cli
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.tracking import resolve_tracking_uri
from dqnrepro.tracking.writes import PARAM_VALUE_LIMIT, TRUNCATION_MARKER, flatten
from dqnrepro.train import run_training


def test_short_run_leaves_params_metrics_tags_and_artifacts(train, client, tmp_path):
    result = train(["+experiment=cartpole_corrected", "num_seeds=2", "seed=5", *SMOKE, "eval.episodes=2"])
    assert [a.seed for a in result.agents] == [5, 6]
    for agent in result.agents:
        run = client.get_run(agent.run_id)
        # named by the preset, what the overrides change (shortened) and the seed
        label = "batch_size=32 gradient_steps=1 learning_starts=64 +4 more"
        assert run.info.run_name == f"cartpole_corrected/{label}/seed{agent.seed}"
        assert run.info.status == "FINISHED"
        tags = run.data.tags
        assert tags["study"] == result.study and tags["seed"] == str(agent.seed)
        assert (
            tags["variant"] == "+experiment=cartpole_corrected agent.batch_size=32 agent.gradient_steps=1 "
            "agent.learning_starts=64 agent.train_every=1 budget.env_steps=300 budget.episodes=null "
            "eval.episodes=2"
        )  # seed and logging settings are not part of the variant
        assert len(tags["git_commit"]) >= 7 and tags["dqnrepro_version"]
        params = run.data.params
        assert params["agent.gamma"] == "0.99" and params["replay.capacity"] == "50000"
        assert params["network._target_"] == "dqnrepro.networks.MLP" and params["seed"] == "5"
        episodes = client.get_metric_history(agent.run_id, "episode/return")
        lengths = client.get_metric_history(agent.run_id, "episode/length")
        assert [m.step for m in episodes] == list(range(len(episodes))) and len(episodes) >= 3
        assert [m.value for m in episodes] == [m.value for m in lengths]  # CartPole: return = length
        assert sum(m.value for m in lengths) <= 300
        for key in ("train/loss", "train/q_mean", "train/epsilon", "train/sps"):
            history = client.get_metric_history(agent.run_id, key)
            assert history, key
        assert [m.step for m in client.get_metric_history(agent.run_id, "train/epsilon")] == [
            50,
            100,
            150,
            200,
            250,
            300,
        ]
        metrics = run.data.metrics
        for key in (
            "summary/success_rate",
            "summary/mean_score",
            "summary/last100_mean",
            "summary/final_eval_mean",
            "summary/wall_time_s",
            "eval/return_mean",
            "eval/return_std",
        ):
            assert key in metrics, key
        assert metrics["summary/final_eval_mean"] == pytest.approx(agent.final_eval_mean)
        assert metrics["summary/mean_score"] == pytest.approx(sum(m.value for m in episodes) / len(episodes))
        artifacts = {a.path for a in client.list_artifacts(agent.run_id)}
        assert {"config.yaml", "overrides.yaml", "checkpoint.pt", "policy.pt", "episodes.csv"} <= artifacts
        local = Path(client.download_artifacts(agent.run_id, "checkpoint.pt", str(tmp_path)))
        ckpt = load_checkpoint(local)
        assert ckpt["seed"] == agent.seed and ckpt["run_id"] == agent.run_id and ckpt["env_step"] == 300
        assert ckpt["online"]["hidden.0.weight"].shape == (1, 4, 128)
        assert ckpt["replay"]["obs"].shape == (1, 50_000, 4)


def test_flatten_truncates_long_values_with_a_marker():
    flat = flatten({"a": {"b": 1, "c": [1, 2]}, "long": "x" * (PARAM_VALUE_LIMIT + 10)})
    assert flat["a.b"] == "1" and flat["a.c"] == "[1, 2]"
    assert len(flat["long"]) == PARAM_VALUE_LIMIT and flat["long"].endswith(TRUNCATION_MARKER)


def test_tracking_uri_resolution(tmp_path, monkeypatch):
    assert resolve_tracking_uri(None, tmp_path) == f"sqlite:///{tmp_path.resolve()}/mlflow.db"
    assert resolve_tracking_uri("sqlite:///rel/x.db", tmp_path) == f"sqlite:///{tmp_path.resolve()}/rel/x.db"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://127.0.0.1:1234")
    assert resolve_tracking_uri("sqlite:///ignored.db", tmp_path) == "http://127.0.0.1:1234"


def test_cli_logs_to_mlflow_db_in_the_current_folder(tmp_path):
    """`python -m dqnrepro.train` from any folder: mlflow.db there (absolute URI), no ./mlruns file store."""
    env = subprocess_env()
    env.pop("MLFLOW_TRACKING_URI", None)
    out = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole_corrected", *SMOKE],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "mlflow.db").exists() and not (tmp_path / "mlruns").exists()
    assert f"sqlite:///{tmp_path.resolve()}/mlflow.db" in out.stdout
    assert "  checkpoint: " in out.stdout and "final greedy eval" in out.stdout
    bar = out.stderr.replace("\r", "\n").splitlines()
    assert any("300/300" in line and " eps " in line and " sps " in line and " ret " in line for line in bar)
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    ckpt = Path(runs[0].data.tags["checkpoint"])
    assert ckpt.is_absolute() and ckpt.exists() and str(ckpt).startswith(str(tmp_path.resolve()))


def test_runs_reach_a_real_mlflow_server_through_the_environment(mlflow_server, tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_server)
    overrides = ["+experiment=cartpole_corrected", *SMOKE]
    cfg = compose_config(
        [
            *overrides,
            "tracking_uri=sqlite:///not-used.db",
            f"output_dir={tmp_path / 'out'}",
            "logging.progress=false",
        ]
    )
    result = run_training(cfg, overrides)
    assert result.tracking_uri == mlflow_server
    client = MlflowClient(mlflow_server)
    run = client.get_run(result.agents[0].run_id)
    assert run.info.status == "FINISHED"
    assert len(client.get_metric_history(run.info.run_id, "episode/return")) >= 3
    assert "checkpoint.pt" in {a.path for a in client.list_artifacts(run.info.run_id)}
    assert not (tmp_path / "not-used.db").exists()


def test_logging_mlflow_false_trains_the_same_agent_without_touching_any_store(tmp_path):
    store = tmp_path / "never" / "mlflow.db"
    common = [
        *SMOKE,
        "+experiment=cartpole_corrected",
        "logging.progress=false",
        f"tracking_uri=sqlite:///{store}",
    ]
    off = run_training(compose_config([*common, "logging.mlflow=false", f"output_dir={tmp_path / 'off'}"]))
    assert not store.exists() and not store.parent.exists()
    assert off.agents[0].run_id == "offline-0" and off.agents[0].checkpoint.is_file()
    store.parent.mkdir()
    on = run_training(compose_config([*common, f"output_dir={tmp_path / 'on'}"]))
    # tracking changes nothing an agent does
    assert on.agents[0].final_eval_mean == off.agents[0].final_eval_mean
    assert (on.agents[0].episode_returns == off.agents[0].episode_returns).all()


def test_processes_creating_one_fresh_store_at_once_all_succeed(tmp_path):
    """Without the creation lock, 4 processes at once on a fresh SQLite store: 9 of 12 failed here
    ("table ... already exists", alembic row mismatches); with it, every one gets its run."""
    uri = f"sqlite:///{tmp_path / 'fresh.db'}"
    script = (
        "import sys; from dqnrepro.tracking import Tracker; "
        "t = Tracker(sys.argv[1], 'race'); t.start_runs([0], ['r'], [{}], {}); t.end_run(0)"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, uri], env=subprocess_env(), stderr=subprocess.PIPE, text=True
        )
        for _ in range(4)
    ]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), [e[-500:] for e in errors if e]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("race").experiment_id])
    assert len(runs) == 4 and {r.info.status for r in runs} == {"FINISHED"}


def test_the_null_tracker_has_every_method_of_the_tracker_interface():
    import inspect

    from dqnrepro.fast.tracker_process import TrackerProcess
    from dqnrepro.tracking import NullTracker, RunTracker, Tracker

    methods = [n for n, v in vars(RunTracker).items() if callable(v) and not n.startswith("_")]
    assert {"log_metrics", "end_run", "close", "attach"} <= set(methods)
    for name in methods:
        interface = list(inspect.signature(getattr(RunTracker, name)).parameters)
        for cls in (Tracker, TrackerProcess, NullTracker):
            assert list(inspect.signature(getattr(cls, name)).parameters) == interface, (cls, name)
    null = NullTracker()
    null.start_runs([7, 8], ["a/seed7", "a/seed8"], [{}, {}], {})
    null.log_metrics(8, {"x": 1.0}, step=0)
    null.end_run(7, "FAILED", "why")
    assert null.runs == {7: "offline-0", 8: "offline-1"} and null.flush() and null.close(Path("x")) is None


def test_every_kind_of_deferred_write_has_a_place_in_unsent_json():
    from dqnrepro.tracking.writes import ArtifactWrite, EndJobRuns, RunEnd, TagsWrite, send, unsent_entry

    record: dict = {}
    unsent_entry(record, TagsWrite("r1", {"checkpoint": "c.pt"}))
    unsent_entry(record, ArtifactWrite("r1", "/x/episodes.csv", None))
    unsent_entry(record, RunEnd("r1", "FAILED", "non-finite loss"))
    unsent_entry(record, RunEnd("r2", "FINISHED", None))
    unsent_entry(record, EndJobRuns("7", "/x/checkpoint.pt", "FAILED", "lost"))
    assert record == {
        "runs": {
            "r1": {
                "tags": {"checkpoint": "c.pt", "status_reason": "non-finite loss"},
                "artifacts": [["/x/episodes.csv", None]],
                "status": "FAILED",
            },
            "r2": {"status": "FINISHED"},
        },
        "end_job_runs": [["7", "/x/checkpoint.pt", "FAILED", "lost"]],
    }
    with pytest.raises(TypeError, match="unsent.json has no place for a dict"):
        unsent_entry(record, {"run_id": "r1"})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="no way to send a str"):
        send(None, "set_tag")  # type: ignore[arg-type]


def _store_contents(client: MlflowClient, run_id: str) -> dict:
    """What a run holds, less what differs between any two jobs (times, ids, folders, the tracker's key)."""
    run = client.get_run(run_id)
    metrics = {
        key: [(m.step, m.value) for m in client.get_metric_history(run_id, key)] for key in run.data.metrics
    }
    timing = ("summary/wall_time_s", "summary/env_steps_per_s", "train/sps", "summary/core_s")
    timing += ("summary/time_to_solve_wall_s", "summary/time_to_solve_core_s")
    return {
        "status": run.info.status,
        "metrics": {k: v for k, v in metrics.items() if k not in timing},
        "params": {
            k: v
            for k, v in run.data.params.items()
            if k not in ("output_dir", "study", "logging.mlflow_process")
        },
        "tags": sorted(set(run.data.tags) - {"overrides"}),
        "artifacts": sorted(a.path for a in client.list_artifacts(run_id)),
    }


def test_mlflow_in_a_process_of_its_own_logs_what_the_job_itself_logs(train, client):
    common = ["+experiment=cartpole_corrected", "num_seeds=2", *SMOKE]
    inline = train([*common, "logging.mlflow_process=inline"], study="inline")
    separate = train([*common, "logging.mlflow_process=separate"], study="separate")
    for a, b in zip(inline.agents, separate.agents, strict=True):
        assert a.run_id != b.run_id
        assert _store_contents(client, a.run_id) == _store_contents(client, b.run_id)
        assert client.get_run(b.run_id).data.params["logging.mlflow_process"] == "separate"


def test_the_mlflow_process_raises_its_errors_in_the_job(tmp_path):
    from dqnrepro.config import ConfigError
    from dqnrepro.fast.tracker_process import TrackerProcess

    not_a_store = tmp_path / "notes.db"
    not_a_store.write_text("my notes")
    with pytest.raises(ConfigError, match="is not an SQLite database"):
        TrackerProcess(f"sqlite:///{not_a_store}", "x")
    assert not_a_store.read_text() == "my notes"
    tracker = TrackerProcess(f"sqlite:///{tmp_path / 'm.db'}", "x")
    assert set(tracker.start_runs([3], ["x/seed3"], [{}], {"a": "1"})) == {3}
    tracker.set_tags(4, {"k": "v"})  # no such agent: sent without waiting, so the next call raises
    with pytest.raises(KeyError):
        tracker.flush()
    tracker.log_metrics(3, {"m": 2.0}, step=7)
    tracker.end_run(3)
    assert tracker.flush() and tracker.close(tmp_path / "unsent.json") is None
    client = MlflowClient(f"sqlite:///{tmp_path / 'm.db'}")
    run = client.get_run(tracker.runs[3])
    assert run.info.status == "FINISHED" and [
        (m.step, m.value) for m in client.get_metric_history(run.info.run_id, "m")
    ] == [(7, 2.0)]


def test_a_command_line_job_leaves_mlflow_to_its_own_process(tmp_path):
    """The job's process never imports MLflow (its import overlaps the job's start-up elsewhere); the
    runs are all there."""
    env = subprocess_env()
    env.pop("MLFLOW_TRACKING_URI", None)
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "dqnrepro.train", "+experiment=cartpole_corrected", *SMOKE,
         "num_seeds=2", "logging.progress=false"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    imported = [line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines() if "import time:" in line]
    assert "torch" in imported and not [m for m in imported if m.split(".")[0] == "mlflow"]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
    assert len(runs) == 2 and {r.info.status for r in runs} == {"FINISHED"}
    assert all("checkpoint.pt" in {a.path for a in client.list_artifacts(r.info.run_id)} for r in runs)


def test_episodes_csv_is_what_pandas_wrote():
    """episodes.csv is written without pandas (its import was ~0.4 s of every job): the same bytes."""
    import pandas as pd

    from dqnrepro.state import EPISODE_COLUMNS, EpisodeRecord, episodes_csv

    returns = [13.0, -200.0, 0.1, -0.0, 1e-07, 2.5e16, 123456789.12345678, -1.2345678901234567, float("nan")]
    returns += [float("inf"), float(np.float32(0.3)), 1 / 3]
    records = [EpisodeRecord(i, r, 10 + i, 100 * (i + 1)) for i, r in enumerate(returns)]
    for chosen in (records, records[:1], []):
        expected = pd.DataFrame(chosen, columns=EPISODE_COLUMNS).to_csv(index=False)
        assert episodes_csv(chosen) == expected


def test_runs_are_named_by_what_sets_them_apart_and_a_sweeps_parent_by_its_sweep(tmp_path):
    from dqnrepro.job import run_name

    assert run_name("cartpole", "+experiment=cartpole", 0) == "cartpole/seed0"  # the preset as it is
    assert run_name("cartpole", "+experiment=cartpole learner=qr optimizer.lr=3e-4", 1) == (
        "cartpole/learner=qr optimizer.lr=3e-4/seed1"
    )
    done = train_cli(
        [
            "-m",
            "+experiment=cartpole_corrected",
            "smoke=true",
            "optimizer.lr=1e-3,5e-4",
            f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}",
        ],
        tmp_path,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
    names = sorted(r.info.run_name for r in runs)
    assert names == [
        "cartpole_corrected/optimizer.lr=0.0005/seed0",
        "cartpole_corrected/optimizer.lr=0.001/seed0",
        "cartpole_corrected/sweep optimizer.lr=1e-3,5e-4",
    ], names
    children = [r for r in runs if r.data.tags.get("sweep") != "parent"]
    assert all(r.data.tags.get("smoke") == "true" for r in children)  # a check that it runs, tagged
