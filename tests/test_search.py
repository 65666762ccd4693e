"""Optuna searches through Hydra: trials record their objective, and a second run resumes the study;
the objectives a job can return."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser

from benchmarks.search_trials import enqueue
from conftest import SMOKE, subprocess_env
from dqnrepro.costs import solve_cost
from dqnrepro.ending import TrainResult, report, verdict
from dqnrepro.state import AgentResult
from dqnrepro.uris import runs_view
from hydra_plugins.dqnrepro_optuna_sweeper.optuna_sweeper import distribution


def _search(cwd, trials):
    cmd = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        "-m",
        "+experiment=cartpole_corrected",
        "+hparams_search=cartpole_optuna",
        *SMOKE,
        f"hydra.sweeper.n_trials={trials}",
        "hydra.sweeper.n_jobs=2",  # two trials at a time: two batches for the test's three trials
    ]
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600, env=subprocess_env())
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_a_search_records_its_trials_and_resumes_adding_trials(tmp_path):
    _search(tmp_path, 2)
    study = optuna.load_study(study_name="cartpole_optuna", storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 2
    assert all(t.value is not None and t.value >= 8 for t in study.trials)  # an IQM of real episode returns
    assert {"optimizer.lr", "agent.batch_size", "network.hidden_sizes"} <= set(study.trials[0].params)
    first_params = [t.params for t in study.trials]
    out = _search(tmp_path, 1)
    assert "2 earlier trial(s), adding 1" in out.stderr + out.stdout
    study = optuna.load_study(study_name="cartpole_optuna", storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    assert len(study.trials) == 3 and [t.params for t in study.trials[:2]] == first_params


@pytest.mark.parametrize(
    "spec,expected",
    [
        ("tag(log, interval(1e-4, 3e-3))", optuna.distributions.FloatDistribution(1e-4, 3e-3, log=True)),
        ("tag(int, interval(1, 5))", optuna.distributions.IntDistribution(1, 5)),
        ("interval(0.5, 2)", optuna.distributions.FloatDistribution(0.5, 2.0)),
        ("range(10, 40, 10)", optuna.distributions.IntDistribution(10, 30, step=10)),
        ("choice(32, 64)", optuna.distributions.CategoricalDistribution([32, 64])),
        (
            "choice([64,64], [128,128])",
            optuna.distributions.CategoricalDistribution(["[64,64]", "[128,128]"]),
        ),
    ],
)
def test_search_space_syntax(spec, expected):
    assert distribution(OverridesParser.create().parse_override(f"x={spec}")) == expected


def test_a_search_space_value_that_is_not_a_sweep_is_refused():
    with pytest.raises(ValueError, match="use choice"):
        distribution(OverridesParser.create().parse_override("optimizer.lr=0.1"))


def _agent(seed: int, solved: bool, core_s: float) -> AgentResult:
    summary = {"solved": float(solved), "core_s": core_s}
    return AgentResult(seed, f"run{seed}", 500.0 if solved else 100.0, 0.0, summary, Path("x"), np.zeros(1))


def test_unsolved_then_core_s_counts_unsolved_seeds_first_then_core_seconds_per_solved_seed():
    # hand-worked: two of three seeds solved, 100 + 200 + 300 core-s spent -> 600 / 2 = 300 per solved seed
    agents = [_agent(0, True, 100.0), _agent(1, True, 200.0), _agent(2, False, 300.0)]
    assert solve_cost(agents) == pytest.approx(1 + 300 / 10_000)
    assert solve_cost(agents, failed=1) == pytest.approx(2 + 300 / 10_000)  # a diverged agent: unsolved
    assert solve_cost(agents[:2]) == pytest.approx(150 / 10_000)
    # solving one more seed beats any saving: 9,000 core-s per solved seed, all solved, ranks first
    assert solve_cost([_agent(0, True, 9_000.0)]) < solve_cost([_agent(0, True, 1.0), _agent(1, False, 0.0)])
    # none solved, or a cost past the scale: capped just under the next unsolved seed
    assert solve_cost([_agent(0, False, 50.0)]) == pytest.approx(1 + 9_999 / 10_000)
    assert solve_cost([_agent(0, True, 50_000.0)]) == pytest.approx(9_999 / 10_000)


def test_a_job_returns_the_objective_it_was_given(train):
    result = train(
        ["+experiment=cartpole_corrected", *SMOKE, "num_seeds=2", "objective=unsolved_then_core_s"]
    )
    assert result.objective == solve_cost(result.agents)
    # 300 env steps never balance 475: both unsolved, the cost part capped
    assert result.objective == pytest.approx(2 + 9_999 / 10_000)
    assert verdict(result).startswith("CartPole-v1: NOT SOLVED, 0/2 seeds solved")


def test_the_last_line_says_solved_or_not_against_the_envs_threshold():
    def result(*agents: AgentResult) -> TrainResult:
        return TrainResult(
            "x",
            "s",
            "v",
            "uri",
            "0",
            Path("out"),
            41.25,
            20_000,
            list(agents),
            {},
            "iqm",
            "CartPole-v1",
            475.0,
            10,
        )

    assert verdict(result(_agent(0, True, 9.0))) == (
        "CartPole-v1: SOLVED, greedy eval 500.0 +- 0.0 over 10 episodes >= 475 (env.solved_score), "
        "in 41.2 s of training and evaluation"
    )
    assert verdict(result(_agent(0, False, 9.0))).startswith(
        "CartPole-v1: NOT SOLVED, greedy eval 100.0 +- 0.0 over 10 episodes < 475 (env.solved_score)"
    )
    assert verdict(result(_agent(0, True, 9.0), _agent(1, True, 9.0))).startswith(
        "CartPole-v1: SOLVED, 2/2 seeds solved"
    )


def test_the_end_of_run_hint_opens_the_runs_view_of_its_experiment():
    """MLflow 3 opens an experiment in its GenAI view: the hint gives the address that lists the runs,
    on `make ui` for a database, on the server itself (without its credentials) for a server."""
    assert runs_view("sqlite:////tmp/mlflow.db", "3") == "http://127.0.0.1:5000/#/experiments/3/runs"
    assert runs_view("http://me:pw@127.0.0.1:8080/", "7") == "http://127.0.0.1:8080/#/experiments/7/runs"
    result = TrainResult(
        "x", "s", "v", "sqlite:////tmp/m.db", "4", Path("out"), 1.0, 10, [_agent(0, True, 9.0)]
    )
    assert "  its runs: http://127.0.0.1:5000/#/experiments/4/runs" in report(result).splitlines()
    offline = TrainResult(
        "x", "s", "v", "sqlite:////tmp/m.db", "", Path("out"), 1.0, 10, [_agent(0, True, 9.0)]
    )
    hint = report(offline)  # logging.mlflow=false: no experiment, so no address that would show nothing
    assert (
        "MLflow: off (logging.mlflow=false)" in hint and "#/experiments" not in hint and "ui --" not in hint
    )


def test_a_studys_trials_become_a_csv_with_the_solve_costs_two_readings(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(study_name="s", storage=storage, direction="minimize")
    for value in (2.0153, 0.0031):
        trial = study.ask({"optimizer.lr": optuna.distributions.FloatDistribution(1e-4, 1e-2, log=True)})
        study.tell(trial, value)
    study.ask()  # a trial cut off: RUNNING, in the CSV, not among the best
    out = tmp_path / "trials.csv"
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "search_trials.py"
    cmd = [
        sys.executable,
        str(script),
        "--storage",
        storage,
        "--study",
        "s",
        "--csv",
        str(out),
        "--solve-cost",
    ]
    printed = subprocess.run(cmd, capture_output=True, text=True, env=subprocess_env(), check=True).stdout
    table = pd.read_csv(out)
    assert list(table["state"]) == ["COMPLETE", "COMPLETE", "RUNNING"]
    assert list(table["unsolved"][:2]) == [2, 0]  # "two seeds unsolved, 153 core-s per solved seed"
    assert np.allclose(table["core_s_per_solved"][:2], [153.0, 31.0])
    assert "2 of 3 trials completed; the 2 best:" in printed
    assert printed.index("0.0031") < printed.index("2.015")  # minimised: the cheapest solve first


def test_search_trials_fails_a_cut_off_pieces_trials_and_queues_informed_ones(tmp_path):
    """Before a piece: the trials a cut-off piece left RUNNING become FAIL, and the informed trials of a
    YAML file are queued with their why; a real Optuna study in SQLite, the script as a user runs it."""
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.create_study(study_name="s", storage=storage, direction="minimize")
    study.tell(study.ask({"lr": optuna.distributions.FloatDistribution(1e-4, 1e-2, log=True)}), 1.5)
    study.ask()  # cut off
    queued = tmp_path / "informed.yaml"
    queued.write_text("- why: the paper's lr\n  params: {lr: 2.5e-4}\n- params: {lr: 1.0e-3}\n")
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "search_trials.py"
    cmd = [sys.executable, str(script), "--storage", storage, "--study", "s", "--fail-stale"]
    printed = subprocess.run(
        [*cmd, "--enqueue", str(queued)], capture_output=True, text=True, env=subprocess_env(), check=True
    ).stdout
    assert "marked FAIL (left RUNNING by a cut-off piece): [1]" in printed and "queued 2" in printed
    states = [t.state.name for t in optuna.load_study(study_name="s", storage=storage).trials]
    assert states == ["COMPLETE", "FAIL", "WAITING", "WAITING"]
    trial = optuna.load_study(study_name="s", storage=storage).ask()  # the next piece's first trial
    assert trial.suggest_float("lr", 1e-4, 1e-2, log=True) == 2.5e-4  # what the sweeper's ask gives
    assert trial.user_attrs["why"] == "the paper's lr"
    # the next piece's file keeps the earlier entries: only new ones queue (the script's own function,
    # in this process: the script's start, its printing and a study it creates are the runs around it)
    assert enqueue(optuna.load_study(study_name="s", storage=storage), str(queued)) == 0
    fresh = f"sqlite:///{tmp_path / 'fresh.db'}"  # a search's first piece: the study does not exist yet
    subprocess.run(
        [sys.executable, str(script), "--storage", fresh, "--study", "new", "--enqueue", str(queued)],
        check=True,
        env=subprocess_env(),
        capture_output=True,
    )
    new = optuna.load_study(study_name="new", storage=fresh)
    assert new.direction == optuna.study.StudyDirection.MINIMIZE and len(new.trials) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("lr: 1.0\n")
    with pytest.raises(SystemExit, match="bad.yaml: expected a list of entries"):
        enqueue(optuna.load_study(study_name="s", storage=storage), str(bad))
    bad.write_text("- why: a: b\n")  # a colon in an unquoted why: said with the file, not a traceback
    refused = subprocess.run(
        [*cmd, "--enqueue", str(bad)], capture_output=True, text=True, env=subprocess_env()
    )
    assert refused.returncode != 0 and "bad.yaml: not a readable YAML file" in refused.stderr
    assert "Traceback" not in refused.stderr
