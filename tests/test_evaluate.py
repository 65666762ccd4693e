"""dqnrepro-evaluate and the self-describing policy: a trained agent replayed from its folder, its policy
file, its checkpoint or its MLflow run id alone (a new folder holding only the store), the same episodes
on the same seeds; the evaluation logged as a new run, the trained run untouched; what it loads refused
by name when it is not a dqnrepro policy. A real training (the cartpole preset, solved in seconds) into a
real SQLite store."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import torch
from mlflow.tracking import MlflowClient

from conftest import compose_config
from dqnrepro.config import ConfigError
from dqnrepro.evaluate import main
from dqnrepro.policy import read_policy
from dqnrepro.policy_model import policy_models
from dqnrepro.train import run_training
from dqnrepro.video import gif_frames


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """The cartpole preset, one seed, trained until solved (a few seconds), in a store of its own, its
    best periodic evaluation's policy kept."""
    root = tmp_path_factory.mktemp("trained")
    overrides = [
        "+experiment=cartpole",
        f"tracking_uri=sqlite:///{root / 'mlflow.db'}",
        f"output_dir={root / 'job'}",
        "logging.progress=false",
        "eval.keep_best=true",  # the preset evaluates every 5k env steps
    ]
    return root, run_training(compose_config(overrides), overrides)


def _returns(out: str) -> list[float]:
    return [float(x) for x in re.findall(r"return ([-\d.]+) \(", out)]


def test_a_trained_agent_replays_the_same_from_folder_file_checkpoint_and_run_id(
    trained, tmp_path, capsys, monkeypatch
):
    root, result = trained
    agent = result.agents[0]
    client = MlflowClient(f"sqlite:///{root / 'mlflow.db'}")
    # its run's model is the policy (MLflow 3's logged model, the dqnrepro flavour), READY
    (model,) = policy_models(client, agent.run_id)
    assert model.source_run_id == agent.run_id and model.model_type == "dqnrepro-policy"
    spec, _ = read_policy(agent.checkpoint.parent / "policy.pt")
    assert spec["env"]["id"] == "CartPole-v1" and spec["trained"]["run_id"] == agent.run_id
    assert spec["learner"]["_target_"].endswith("C51Learner") and spec["observation"]["shape"] == [4]

    assert (
        main([str(root / "job"), "--episodes", "3", "--seed", "11", "--video", "--out", str(tmp_path)]) == 0
    )
    from_folder = capsys.readouterr().out
    assert "env seeds 11..13 (repeat with --seed 11)" in from_folder
    returns = _returns(from_folder)
    assert len(returns) == 3 and "SOLVED" in from_folder and min(returns) >= 475  # the preset solved
    video = tmp_path / "seed0.gif"
    assert gif_frames(video, fps=50) == returns[0]  # one frame per step of the first episode
    for source in (agent.checkpoint.parent / "policy.pt", agent.checkpoint):
        assert main([str(source), "--episodes", "3", "--seed", "11"]) == 0
        assert _returns(capsys.readouterr().out) == returns

    # the run id alone, from a new folder, the job's folder gone: only the store is read
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    finished = client.get_run(agent.run_id)
    store = f"sqlite:///{root / 'mlflow.db'}"
    (root / "job").rename(tmp_path / "job-away")
    try:
        assert main([agent.run_id, "--store", store, "--episodes", "3", "--seed", "11", "--log"]) == 0
    finally:
        (tmp_path / "job-away").rename(root / "job")
    out = capsys.readouterr().out
    assert _returns(out) == returns and f"model {model.model_id}" in out
    logged = re.search(r"logged as run ([0-9a-f]{32})", out).group(1)
    client = client
    evaluation = client.get_run(logged)
    assert evaluation.data.tags["evaluated_run_id"] == agent.run_id
    assert evaluation.data.tags["evaluated_model_id"] == model.model_id
    assert evaluation.info.experiment_id == finished.info.experiment_id
    assert evaluation.data.metrics["eval/return_mean"] == pytest.approx(sum(returns) / 3)
    # the trained run, FINISHED, is exactly as it was
    after = client.get_run(agent.run_id)
    assert after.info.status == "FINISHED" and after.info.end_time == finished.info.end_time
    assert after.data.metrics == finished.data.metrics and after.data.tags == finished.data.tags


def test_what_is_not_a_dqnrepro_policy_is_refused_by_name_and_runs_no_code(trained, tmp_path, capsys):
    root, result = trained
    policy = result.agents[0].checkpoint.parent / "policy.pt"
    ran = tmp_path / "ran"

    class Payload:  # what a pickle runs when it is loaded without weights_only
        def __reduce__(self):
            return (Path.touch, (ran,))

    torch.save({"kind": "policy", "spec": "{}", "online": Payload()}, tmp_path / "pickled.pt")
    payload = torch.load(policy, weights_only=True)
    spec = json.loads(payload["spec"])
    spec["network"]["_target_"] = "os.system"
    torch.save({**payload, "spec": json.dumps(spec)}, tmp_path / "edited.pt")
    spec = json.loads(payload["spec"])  # a helper of a component module, nested in the env's settings
    spec["env"]["kwargs"] = {"x": {"_target_": "dqnrepro.envs._require_package", "module": "this"}}
    torch.save({**payload, "spec": json.dumps(spec)}, tmp_path / "nested.pt")
    torch.save(payload["online"], tmp_path / "bare.pt")
    wrong = {k: v[..., :1] for k, v in payload["online"].items()}
    torch.save({**payload, "online": wrong}, tmp_path / "shapes.pt")
    refusals = {
        "pickled.pt": "cannot be read as tensors and plain data",
        "edited.pt": "network._target_ ('os.system') is not a registered network component",
        "nested.pt": "env.kwargs.x._target_ ('dqnrepro.envs._require_package') is not a registered component",
        "bare.pt": "evaluate the checkpoint.pt beside it",
        "shapes.pt": "do not fit the network its spec builds",
    }
    for name, said in refusals.items():
        assert main([str(tmp_path / name), "--episodes", "1"]) == 2
        assert said in capsys.readouterr().err, name
    assert not ran.exists()
    population = root / "job" / "checkpoint.pt"
    for argv, said in (
        ([str(population)], "is a population checkpoint"),
        (["not-a-run"], "neither a file or folder here nor an MLflow run id"),
        (["0" * 32, "--store", f"sqlite:///{tmp_path / 'none.db'}"], "does not exist"),
        ([str(policy), "--episodes", "0"], "--episodes (0) must be in"),
        ([str(policy), "--epsilon", "2"], "--epsilon (2.0) must be in [0, 1]"),
        ([str(root / "job"), "--agent", "7"], "no agent of seed 7"),
    ):
        assert main([*argv]) == 2
        assert said in capsys.readouterr().err, argv
    assert not (tmp_path / "none.db").exists()  # a run id is looked up, never a store created
    with pytest.raises(ConfigError, match="bare weights"):
        read_policy(tmp_path / "bare.pt")


def test_the_best_periodic_evaluation_policy_is_kept_and_replayed(trained, capsys):
    root, result = trained
    agent = result.agents[0]
    client = MlflowClient(f"sqlite:///{root / 'mlflow.db'}")
    spec, _ = read_policy(agent.checkpoint.parent / "best_policy.pt")
    periodic = [m.value for m in client.get_metric_history(agent.run_id, "eval/return_mean")][
        :-1
    ]  # the last: final
    assert periodic and spec["trained"]["eval_mean"] == max(periodic)
    assert spec["trained"]["evaluation"] == "best periodic evaluation"
    (model,) = policy_models(client, agent.run_id, "best_policy")
    assert (
        main(
            [
                agent.run_id,
                "--store",
                f"sqlite:///{root / 'mlflow.db'}",
                "--best",
                "--episodes",
                "2",
                "--seed",
                "4",
            ]
        )
        == 0
    )
    from_run = _returns(capsys.readouterr().out)
    assert main([str(root / "job"), "--best", "--episodes", "2", "--seed", "4"]) == 0
    assert _returns(capsys.readouterr().out) == from_run  # the same policy, from the folder


def test_a_policy_whose_spec_never_ends_an_episode_is_cut_at_the_cap(trained, tmp_path, capsys):
    root, result = trained
    payload = torch.load(result.agents[0].checkpoint.parent / "policy.pt", weights_only=True)
    spec = json.loads(payload["spec"])
    spec["env"]["max_episode_steps"] = 10**12  # an episode that would play for days
    torch.save({**payload, "spec": json.dumps(spec)}, tmp_path / "endless.pt")
    assert (
        main([str(tmp_path / "endless.pt"), "--episodes", "2", "--seed", "3", "--max-episode-steps", "700"])
        == 0
    )
    out = capsys.readouterr()
    assert re.findall(r"\((\d+) steps\)", out.out) == ["700", "700"]  # a solved CartPole balances past 500
    assert out.err.count("cut at 700 steps (--max-episode-steps)") == 2
    assert main([str(tmp_path / "endless.pt"), "--max-episode-steps", "0"]) == 2


def test_a_run_on_a_server_is_found_by_its_id(tmp_path, mlflow_server, capsys):
    overrides = [
        "+experiment=cartpole",
        "smoke=true",
        f"tracking_uri={mlflow_server}",
        f"output_dir={tmp_path / 'job'}",
        "logging.progress=false",
    ]
    [agent] = run_training(compose_config(overrides), overrides).agents
    assert main([agent.run_id, "--store", mlflow_server, "--episodes", "1"]) == 0, capsys.readouterr().err[
        -1500:
    ]
    assert "return" in capsys.readouterr().out


def test_a_files_claim_to_be_a_run_is_logged_as_a_claim(trained, tmp_path, capsys):
    root, result = trained
    store = f"sqlite:///{root / 'mlflow.db'}"
    payload = torch.load(result.agents[0].checkpoint.parent / "policy.pt", weights_only=True)
    spec = json.loads(payload["spec"])
    other = torch.load(result.agents[0].checkpoint.parent / "policy.pt", weights_only=True)["online"]
    forged = {k: torch.zeros_like(v) for k, v in other.items()}  # weights the run never had
    torch.save({**payload, "online": forged, "spec": json.dumps(spec)}, tmp_path / "forged.pt")
    assert main([str(tmp_path / "forged.pt"), "--store", store, "--episodes", "1", "--log"]) == 0
    logged = re.search(r"logged as run ([0-9a-f]{32})", capsys.readouterr().out).group(1)
    from mlflow.tracking import MlflowClient

    client = MlflowClient(store)
    tags = client.get_run(logged).data.tags
    assert "evaluated_run_id" not in tags and tags["claimed_run_id"] == spec["trained"]["run_id"]
    trained_run = client.get_run(spec["trained"]["run_id"])
    assert client.get_run(logged).info.experiment_id != trained_run.info.experiment_id


def test_a_policy_whose_spec_builds_a_giant_network_is_refused_before_anything_is_allocated(
    trained, tmp_path, capsys
):
    root, result = trained
    payload = torch.load(result.agents[0].checkpoint.parent / "policy.pt", weights_only=True)
    spec = json.loads(payload["spec"])
    spec["network"]["hidden_sizes"] = [200_000, 200_000]  # 4e10 weights: 160 GB a copy
    torch.save({**payload, "spec": json.dumps(spec)}, tmp_path / "giant.pt")
    assert main([str(tmp_path / "giant.pt"), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "fit the network its spec builds (40,021,600,102 numbers; the file holds 30,310)" in err, err
    assert "Traceback" not in err


def test_last_is_the_newest_trained_job_in_outputs_or_multirun(trained, tmp_path, capsys, monkeypatch):
    import os
    import shutil

    from dqnrepro.agent_lookup import newest_job

    root, result = trained
    agent = result.agents[0].checkpoint.parent
    older = tmp_path / "outputs" / "cartpole" / "2026-12-25_09-00-00"
    sweep_job = tmp_path / "multirun" / "cartpole" / "2026-12-25_10-00-00" / "1"
    for n, job in enumerate((older, sweep_job)):
        shutil.copytree(agent, job / "seed0")
        os.utime(job / "seed0" / "policy.pt", (1_000_000 + n, 1_000_000 + n))
    running = tmp_path / "outputs" / "cartpole" / "2026-12-25_11-00-00"  # newest, but nothing finished yet
    (running / "seed0").mkdir(parents=True)
    (running / "seed0" / "episodes.csv").write_text("episode,return\n")
    assert newest_job(tmp_path) == sweep_job
    os.utime(older / "seed0" / "policy.pt")  # now the most recent
    assert newest_job(tmp_path) == older
    monkeypatch.chdir(tmp_path)
    assert main(["last", "--episodes", "1", "--seed", "5"]) == 0
    assert "seed0: CartPole-v1" in capsys.readouterr().out
    shutil.copy(agent / "policy.pt", tmp_path / "copied.pt")  # moved out of its job: named by its run
    assert main([str(tmp_path / "copied.pt"), "--episodes", "1"]) == 0
    assert "cartpole/seed0: CartPole-v1" in capsys.readouterr().out
    monkeypatch.chdir(tmp_path / "outputs")
    assert main(["last"]) == 2
    assert "last: no trained job under" in capsys.readouterr().err
