"""A researcher's own components from a package of their own: the example plugin
(examples/dqnrepro-munchausen, installed by `make install` as a user installs theirs) used as a user
would, and the plugins that must be refused (one that fails to import, one that claims a name or an
option already taken), each a real installed distribution on Python's import path."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_refill import _finish, _same_outputs, _train, _wait_for_glob

from analysis.ledger import export
from conftest import ROOT, subprocess_env
from dqnrepro import registry
from dqnrepro.policy import PolicyError, read_policy, save_policy

PLUGIN = "dqnrepro_munchausen"
JOB = [
    "+experiment=cartpole_corrected",
    "budget.env_steps=1000",
    "agent.learning_starts=200",
    "eval.episodes=2",
    "logging.progress=false",
    "logging.train_every_env_steps=250",
]


def test_the_plugin_adds_its_options_with_no_line_inside_dqnrepro_naming_them():
    assert "dqnrepro_munchausen.components.MunchausenLearner" in registry.components("learner")
    assert registry.component("dqnrepro_munchausen.components.MunchausenLearner").origin.startswith(
        "dqnrepro-munchausen 0.1.0"
    )
    named = [p for p in (ROOT / "src").rglob("*") if p.is_file() and b"munchausen" in p.read_bytes().lower()]
    assert named == []
    # --help lists the plugin's options from its conf folder, importing neither its code nor torch
    code = "import sys; from dqnrepro.usage import train_help; t = train_help(); "
    code += f"print(json.dumps([t, '{PLUGIN}' in sys.modules, 'torch' in sys.modules]))"
    done = subprocess.run(
        [sys.executable, "-c", f"import json; {code}"], capture_output=True, text=True, env=subprocess_env()
    )
    text, imported_plugin, imported_torch = json.loads(done.stdout)
    assert "(plugins: munchausen)" in text and "(plugins: chain)" in text and "(plugins: apex)" in text
    assert not imported_plugin and not imported_torch


def test_munchausen_target_on_hand_worked_numbers():
    from dqnrepro_munchausen.components import munchausen_target

    # uniform policies (q equal): tau log pi = log 1/2 = -0.693147 (inside [l0, 0]); the soft value of
    # s' is tau logsumexp(q / tau) = log 2; y = 1 + 0.9 (-0.693147) + 0.99 (0.693147) = 1.062384
    flat = torch.zeros(1, 1, 2)
    y = munchausen_target(
        torch.ones(1, 1),
        torch.full((1, 1), 0.99),
        flat,
        torch.zeros(1, 1, dtype=torch.long),
        flat,
        0.9,
        1.0,
        -1.0,
    )
    assert y.item() == pytest.approx(1.062384, abs=1e-6)
    # a clipped log-policy (log pi(a=0) = -10.0000454 < l0 = -1: the bonus is 0.9 x -1) and an episode's
    # end (discount 0): y = r - 0.9
    steep = torch.tensor([[[0.0, 10.0]]])
    y = munchausen_target(
        torch.ones(1, 1), torch.zeros(1, 1), steep, torch.zeros(1, 1, dtype=torch.long), steep, 0.9, 1.0, -1.0
    )
    assert y.item() == pytest.approx(0.1, abs=1e-6)
    # the soft value of a steep s': tau logsumexp = 10 + log(1 + e^-10)
    y = munchausen_target(
        torch.zeros(1, 1), torch.ones(1, 1), flat, torch.zeros(1, 1, dtype=torch.long), steep, 0.9, 1.0, -1.0
    )
    assert y.item() == pytest.approx(0.9 * -math.log(2) + 10 + math.log1p(math.exp(-10)), abs=1e-5)


def test_the_apex_ladder_on_hand_worked_numbers_and_its_frequencies():
    from dqnrepro_munchausen.components import ApeXEpsilons, apex_epsilons

    # E = 3, base 0.4, alpha 7: 0.4 ** 1, 0.4 ** 4.5, 0.4 ** 8
    np.testing.assert_allclose(apex_epsilons(3, 0.4, 7.0), [0.4, 0.016190861, 0.00065536], rtol=1e-6)
    assert apex_epsilons(1, 0.4, 7.0).tolist() == [0.4]
    rule = ApeXEpsilons()
    assert rule.schedule(0) == rule.schedule(10**6) == 0.4
    q = torch.tensor([0.0, 1.0]).expand(2, 3, 2)  # two agents, three envs, greedy action 1
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    draws = np.stack([rule.select(q, [0.4, 0.4], rngs) for _ in range(20_000)])  # [N, K, E]
    non_greedy = (draws == 0).mean(axis=(0, 1))  # epsilon_i / 2: half the random actions are greedy
    for rate, expected, tolerance in zip(
        non_greedy, [0.2, 0.0081, 0.00033], [0.006, 0.0015, 0.0003], strict=True
    ):
        assert abs(rate - expected) < tolerance, (non_greedy, expected)  # ~3 standard errors of 40,000 draws
    with pytest.raises(ValueError, match="base"):
        ApeXEpsilons(base=1.5)


def test_the_plugins_action_rule_trains_and_logs_its_parameter(train, client):
    result = train([*JOB, "exploration=apex", "env.num_envs=4", "num_seeds=2"])
    assert all(len(agent.episode_returns) > 5 for agent in result.agents)
    history = client.get_metric_history(result.agents[0].run_id, "train/epsilon_base")
    assert history and {point.value for point in history} == {0.4}


def _policy(result, seed: int) -> dict:
    [agent] = [a for a in result.agents if a.seed == seed]
    return torch.load(agent.checkpoint.parent / "policy.pt", weights_only=True)["online"]


def test_a_munchausen_population_trains_each_seed_as_alone(train, client):
    both = train([*JOB, "learner=munchausen", "num_seeds=2"], study="both")
    # the run and the policy file say which plugin trained them, so a result names its code
    recorded = json.loads(client.get_run(both.agents[0].run_id).data.tags["plugins"])
    assert (
        recorded["dqnrepro-munchausen"]["version"] == "0.1.0"
        and "entry_point" in recorded["dqnrepro-munchausen"]
    )
    spec, _ = read_policy(both.agents[0].checkpoint.parent / "policy.pt")
    assert spec["plugins"] == recorded
    rows = export(client, "both").agents
    assert len(rows) == 2 and all(json.loads(text) == recorded for text in rows["plugins"])
    for seed in (0, 1):
        alone = train([*JOB, "learner=munchausen", f"seed={seed}"], study=f"alone{seed}")
        [a] = alone.agents
        [b] = [x for x in both.agents if x.seed == seed]
        assert np.array_equal(a.episode_returns, b.episode_returns) and len(a.episode_returns) > 5
        mine, theirs = _policy(alone, seed), _policy(both, seed)
        assert all(torch.equal(mine[k], theirs[k]) for k in mine)
    assert not np.array_equal(both.agents[0].episode_returns[:5], both.agents[1].episode_returns[:5])


def test_the_plugins_env_and_learner_resume_exactly_after_sigterm(tmp_path):
    args = [*JOB, "learner=munchausen", "env=chain", "budget.env_steps=1200"]
    args += ["checkpoint.every_env_steps=400", f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}"]
    _finish(_train([*args, f"output_dir={tmp_path / 'whole'}"], tmp_path))
    stopped = _train([*args, f"output_dir={tmp_path / 'cut'}"], tmp_path)
    _wait_for_glob(tmp_path / "cut", "checkpoint.pt", stopped)
    stopped.send_signal(signal.SIGTERM)
    _finish(stopped, expect=128 + signal.SIGTERM)
    out = _finish(_train([*args, f"resume={tmp_path / 'cut' / 'checkpoint.pt'}"], tmp_path))
    assert "resumed" in out
    _same_outputs(tmp_path / "whole", tmp_path / "cut", [0])


def test_plan_prices_a_plugins_learner(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", *JOB, "learner=munchausen", "num_seeds=4", "plan=true"],
        capture_output=True,
        text=True,
        env=subprocess_env(),
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "learner=munchausen num_seeds=4: 1 job(s) x 4 agent(s)" in done.stdout
    assert "one job: about" in done.stdout and "nothing was trained or written" in done.stdout
    assert not list(tmp_path.iterdir())  # plan=true writes nothing


def test_a_policy_of_a_plugin_not_installed_names_the_package_to_install(train, tmp_path):
    [agent] = train([*JOB, "learner=munchausen", "budget.env_steps=300"]).agents
    spec, online = read_policy(agent.checkpoint.parent / "policy.pt")
    gone = {**spec, "plugins": {"dqnrepro-gone": {"version": "2.0", "commit": "abc123"}}}
    gone["learner"] = {**spec["learner"], "_target_": "dqnrepro_gone.components.GoneLearner"}
    path = save_policy(tmp_path / "gone.pt", gone, online)
    with pytest.raises(
        PolicyError, match=r"plugin 'dqnrepro-gone' \(version 2.0, commit abc123\).*pip install"
    ):
        read_policy(path)
    del gone["plugins"]  # a spec that does not record it: the module's package is named all the same
    with pytest.raises(PolicyError, match=r"install the package that provides the module 'dqnrepro_gone'"):
        read_policy(save_policy(tmp_path / "unrecorded.pt", gone, online))


def _installed(site: Path, name: str, module: str, source: str, conf: dict[str, str] | None = None) -> None:
    """A distribution ``name`` installed into ``site`` (its metadata and its entry point), its module's
    package ``module`` with ``source`` and a conf folder of ``conf`` ({relative path: text})."""
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[dqnrepro.components]\n{name} = {module}.components\n")
    package = site / module
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "components.py").write_text(source)
    for relative, text in (conf or {}).items():
        (package / "conf" / relative).parent.mkdir(parents=True, exist_ok=True)
        (package / "conf" / relative).write_text(text)


def _job_with(site: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    env = subprocess_env()
    env["PYTHONPATH"] = f"{site}:{env['PYTHONPATH']}"  # Python's own import path: an installed plugin
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "dqnrepro.train",
            "+experiment=cartpole_corrected",
            "smoke=true",
            f"output_dir={tmp_path / 'out'}",
            f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )


@pytest.mark.parametrize(
    "source,conf,said",
    [
        (
            "import no_such_package\n",
            None,
            "the plugin 'broken' (broken.components, from broken 0.1) failed to import",
        ),
        (
            "from dqnrepro.registry import register\nfrom dqnrepro.learners.dqn import DQNLearner\n"
            "register('learner', 'dqnrepro.learners.dqn.DQNLearner')(type('Mine', (DQNLearner,), {}))\n",
            None,
            "the component name 'dqnrepro.learners.dqn.DQNLearner' is registered twice: by dqnrepro",
        ),
        (
            "",
            {"learner/dqn.yaml": "_target_: dqnrepro.learners.dqn.DQNLearner\n"},
            "the option learner=dqn is claimed twice: by dqnrepro and by the plugin 'broken'",
        ),
    ],
    ids=["fails-to-import", "name-taken", "option-taken"],
)
def test_a_plugin_that_cannot_be_used_is_refused_by_name_before_anything_is_written(
    tmp_path, source, conf, said
):
    site = tmp_path / "site"
    _installed(site, "broken", "broken", source, conf)
    done = _job_with(site, tmp_path)
    assert done.returncode == 2, done.stderr[-2000:]
    assert said in done.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "mlflow.db").exists()
    assert not (tmp_path / "hydra").exists()
