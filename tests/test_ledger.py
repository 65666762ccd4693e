"""The results ledger: real trainings exported from a real store, read back without MLflow."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import ledger as ledger_module
from analysis.ledger import export, merged, read, thinned_curve, write
from conftest import SMOKE


def test_a_curve_is_thinned_to_moving_averages_on_hand_worked_returns():
    returns = np.arange(1.0, 251.0)  # episode i returned i + 1
    steps = np.cumsum(returns)
    curve = thinned_curve(returns, steps, points=5)
    assert curve["episode"].tolist() == [0, 62, 124, 187, 249]
    # the mean of the last 100 episodes (fewer at the start): episodes 0..62 -> 1..63, 25..124 -> 26..125
    assert curve["return_mean100"].tolist() == [1.0, 32.0, 75.5, 138.5, 200.5]
    assert curve["env_step"].tolist() == steps[[0, 62, 124, 187, 249]].tolist()
    assert thinned_curve(returns[:3], steps[:3], points=100)["episode"].tolist() == [0, 1, 2]


def test_a_study_exported_reads_back_without_mlflow_and_a_cell_is_replaced_not_doubled(
    train, client, tmp_path, monkeypatch
):
    study = "ledger-e2e"
    base = [*SMOKE, "+experiment=cartpole_corrected", "num_seeds=2", "eval.every_env_steps=100"]
    first = train(base, study=study)
    new = export(client, study)
    assert len(new.agents) == 2 and set(new.agents["peer"]) == {"dqnrepro"}
    for agent in first.agents:  # each periodic greedy evaluation, as MLflow has it
        history = client.get_metric_history(agent.run_id, "eval/return_mean")
        evals = new.evals[new.evals["seed"] == agent.seed]
        assert len(history) >= 2 and evals["env_step"].tolist() == sorted(m.step for m in history)
        in_order = sorted(history, key=lambda m: (m.step, m.timestamp))  # the final evaluation last
        assert evals["eval_mean"].tolist() == [m.value for m in in_order]
    by_seed = new.agents.set_index("seed")
    for agent in first.agents:
        row = by_seed.loc[agent.seed]
        assert row["final_eval_mean"] == agent.final_eval_mean and row["run_id"] == agent.run_id
        assert row["episodes"] == len(agent.episode_returns) and row["preset"] == "cartpole_corrected"
        assert row["task"] == "CartPole-v1" and row["learner"] == "DQNLearner" and row["numerics"] == 1
        assert row["cpu_model"] not in ("", "unknown") and len(row["code_commit"]) >= 7
    assert new.curves.groupby("seed").size().max() <= ledger_module.CURVE_POINTS
    folder = tmp_path / "results"
    write(merged(read(folder), new), folder)
    saved = {p.name: p.read_bytes() for p in folder.iterdir()}
    write(merged(read(folder), export(client, study)), folder)  # the same cells again: replaced
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == saved
    monkeypatch.setitem(__import__("sys").modules, "mlflow", None)  # read back with no MLflow at all
    back = read(folder)
    pd.testing.assert_frame_equal(
        back.agents[["seed", "final_eval_mean"]], new.agents[["seed", "final_eval_mean"]], check_dtype=False
    )
    monkeypatch.undo()
    # another variant of the same study: its own cells; the seeds it lacks are named
    train([*base, "optimizer.lr=0.01", "num_seeds=1"], study=study)
    both = merged(back, export(client, study))
    assert len(both.agents) == 3 and both.agents["variant_hash"].nunique() == 2
    lr_hash = both.agents[both.agents["variant"].str.contains("lr=0.01")]["variant_hash"].iloc[0]
    assert both.missing_seeds(study, lr_hash, [0, 1, 2]) == [1, 2]
    assert both.missing_seeds(study, new.agents["variant_hash"].iloc[0], [0, 1]) == []


def test_a_file_that_is_not_a_ledger_is_named(tmp_path):
    (tmp_path / "agents.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"agents\.csv lacks the ledger's columns .*not a dqnrepro ledger"):
        read(tmp_path)


def test_two_exports_at_once_both_land_and_other_rows_stay_byte_for_byte(train, store_uri, tmp_path):
    import subprocess
    import sys

    from conftest import subprocess_env

    for study in ("one-writer-a", "one-writer-b"):
        train([*SMOKE, "+experiment=cartpole_corrected", "num_seeds=2"], study=study)
    folder = tmp_path / "results"
    write(
        ledger_module.Ledger(
            pd.DataFrame(columns=ledger_module.AGENT_COLUMNS),
            pd.DataFrame(columns=ledger_module.CURVE_COLUMNS),
        ),
        folder,
    )
    exports = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "analysis.ledger",
                "export",
                "--study",
                study,
                "--store",
                store_uri,
                "--ledger",
                str(folder),
            ],
            env=subprocess_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for study in ("one-writer-a", "one-writer-b")
    ]
    for proc in exports:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0 and "2 agent(s)" in out, err[-1500:]
    both = read(folder)
    assert sorted(both.agents["study"]) == ["one-writer-a"] * 2 + ["one-writer-b"] * 2  # neither lost
    assert not list(folder.glob(".*.tmp"))
    lines = (folder / "agents.csv").read_text().splitlines()
    # a cell of study a exported again, with a value a spreadsheet would run: b's lines are untouched
    again = export(client_of(store_uri), "one-writer-a")
    again.agents["variant"] = '=HYPERLINK("http://x")'
    ledger_module.add(again, folder)
    after = (folder / "agents.csv").read_text().splitlines()
    assert [line for line in after if ",one-writer-b," in f",{line}"] == [
        line for line in lines if ",one-writer-b," in f",{line}"
    ]
    assert all("'=HYPERLINK" in line for line in after if line.startswith("one-writer-a,"))
    assert set(read(folder).agents.query("study == 'one-writer-a'")["variant"]) == {'=HYPERLINK("http://x")'}


def client_of(uri: str):
    from mlflow.tracking import MlflowClient

    return MlflowClient(uri)
