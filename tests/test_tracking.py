"""What a run leaves in MLflow, read back through MLflow's client: a real SQLite store and a real server."""

import subprocess
import sys
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from conftest import SMOKE, compose_config, subprocess_env
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.tracking import PARAM_VALUE_LIMIT, TRUNCATION_MARKER, flatten, resolve_tracking_uri
from dqnrepro.train import run_training


def test_short_run_leaves_params_metrics_tags_and_artifacts(train, client, tmp_path):
    result = train(["+experiment=cartpole", "num_seeds=2", "seed=5", *SMOKE, "eval.episodes=2"])
    assert [a.seed for a in result.agents] == [5, 6]
    for agent in result.agents:
        run = client.get_run(agent.run_id)
        assert run.info.run_name == f"cartpole/seed{agent.seed}"
        assert run.info.status == "FINISHED"
        tags = run.data.tags
        assert tags["study"] == result.study and tags["seed"] == str(agent.seed)
        assert (
            tags["variant"] == "+experiment=cartpole agent.batch_size=32 agent.gradient_steps=1 "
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
        [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole", *SMOKE],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "mlflow.db").exists() and not (tmp_path / "mlruns").exists()
    assert f"sqlite:///{tmp_path.resolve()}/mlflow.db" in out.stdout
    assert "checkpoints:" in out.stdout and "final eval" in out.stdout
    bar = out.stderr.replace("\r", "\n").splitlines()
    assert any("300/300" in line and "eps=" in line and "sps=" in line and "ret=" in line for line in bar)
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("cartpole").experiment_id])
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    ckpt = Path(runs[0].data.tags["checkpoint"])
    assert ckpt.is_absolute() and ckpt.exists() and str(ckpt).startswith(str(tmp_path.resolve()))


def test_runs_reach_a_real_mlflow_server_through_the_environment(mlflow_server, tmp_path, monkeypatch):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_server)
    overrides = ["+experiment=cartpole", *SMOKE]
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
    common = [*SMOKE, "+experiment=cartpole", "logging.progress=false", f"tracking_uri=sqlite:///{store}"]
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
        for _ in range(6)
    ]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), [e[-500:] for e in errors if e]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("race").experiment_id])
    assert len(runs) == 6 and {r.info.status for r in runs} == {"FINISHED"}


def test_the_null_tracker_has_every_method_of_the_tracker_interface():
    import inspect

    from dqnrepro.tracking import NullTracker, RunTracker, Tracker

    methods = [n for n, v in vars(RunTracker).items() if callable(v) and not n.startswith("_")]
    assert {"log_metrics", "end_run", "close", "attach"} <= set(methods)
    for name in methods:
        interface = list(inspect.signature(getattr(RunTracker, name)).parameters)
        for cls in (Tracker, NullTracker):
            assert list(inspect.signature(getattr(cls, name)).parameters) == interface, (cls, name)
    null = NullTracker()
    null.start_runs([7, 8], ["a/seed7", "a/seed8"], [{}, {}], {})
    null.log_metrics(8, {"x": 1.0}, step=0)
    null.end_run(7, "FAILED", "why")
    assert null.runs == {7: "offline-0", 8: "offline-1"} and null.flush() and null.close(Path("x")) is None


def test_every_kind_of_deferred_write_has_a_place_in_unsent_json():
    from dqnrepro.tracking import ArtifactWrite, EndJobRuns, RunEnd, TagsWrite, send, unsent_entry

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
