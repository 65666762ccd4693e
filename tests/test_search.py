"""Optuna searches through Hydra: trials record their objective, and a second run resumes the study."""

import subprocess
import sys

import optuna
import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser

from conftest import SMOKE, subprocess_env
from hydra_plugins.dqnrepro_optuna_sweeper.optuna_sweeper import distribution


def _search(cwd, trials):
    cmd = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        "-m",
        "+experiment=cartpole",
        "+hparams_search=cartpole_optuna",
        *SMOKE,
        f"hydra.sweeper.n_trials={trials}",
    ]
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600, env=subprocess_env())
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_a_search_records_its_trials_and_resumes_adding_trials(tmp_path):
    _search(tmp_path, 3)
    study = optuna.load_study(study_name="cartpole_optuna", storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.COMPLETE] * 3
    assert all(t.value is not None and t.value >= 8 for t in study.trials)  # an IQM of real episode returns
    assert {"optimizer.lr", "agent.batch_size", "network.hidden_sizes"} <= set(study.trials[0].params)
    first_params = [t.params for t in study.trials]
    out = _search(tmp_path, 2)
    assert "3 earlier trial(s), adding 2" in out.stderr + out.stdout
    study = optuna.load_study(study_name="cartpole_optuna", storage=f"sqlite:///{tmp_path / 'optuna.db'}")
    assert len(study.trials) == 5 and [t.params for t in study.trials[:3]] == first_params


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
