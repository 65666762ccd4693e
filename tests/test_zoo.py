"""`make zoo` from the ledger: it trains only the cells the ledger lacks, and docs/zoo.md lists what is
missing with the command that trains it."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pandas as pd
import pytest

from analysis import ledger as ledger_module
from analysis import zoo

ROOT = Path(__file__).resolve().parents[1]


def _zoo_script():
    spec = importlib.util.spec_from_file_location("zoo_script", ROOT / "benchmarks" / "zoo.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["zoo_script"] = module
    spec.loader.exec_module(module)
    return module


def test_missing_seeds_become_jobs_of_consecutive_seeds_two_at_a_time():
    script = _zoo_script()
    assert script.split_in_two(list(range(1000, 1010))) == [list(range(1000, 1005)), list(range(1005, 1010))]
    assert script.split_in_two([1000, 1001, 1002, 1007]) == [[1000, 1001], [1002], [1007]]
    assert script.split_in_two([1004]) == [[1004]]


def _rows(study: str, variant: str, variant_hash: str, peer: str, seeds) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {
                "study": study,
                "variant_hash": variant_hash,
                "seed": s,
                "peer": peer,
                "numerics": 1,
                "variant": variant,
                "final_eval_mean": 500.0,
                "solved_score": 475.0,
                "solved": True,
                "env_steps": 50_000,
                "core_s": 30.0,
                "wall_s": 60.0,
                "cpu_model": "test CPU",
                "cpu_cores": 2,
                "finished_at": "2026-12-22T00:00:00Z",
            }
            for s in seeds
        ]
    ).reindex(columns=ledger_module.AGENT_COLUMNS)


def test_a_second_make_zoo_with_nothing_missing_trains_nothing(tmp_path):
    """Cells in the ledger under the preset's current settings are not trained again; a seed missing
    is the only job; a preset's old settings (another hash) count as missing."""
    script = _zoo_script()
    task = next(t for t in zoo.TASKS if t.name == "cartpole")
    label, overrides = task.variants[0]
    current = script.variant_hash_of(overrides)
    study = zoo.study_of(task)
    empty = pd.DataFrame(columns=ledger_module.CURVE_COLUMNS)
    ledger_module.write(
        ledger_module.Ledger(
            _rows(study, zoo.variant_text(overrides), current, "dqnrepro", zoo.SEEDS), empty
        ),
        tmp_path,
    )
    assert script.missing_cells([task], {label}, [], rerun=False, steps=None, folder=tmp_path) == []
    assert len(script.missing_cells([task], {label}, [], rerun=True, steps=None, folder=tmp_path)) == 1

    ledger_module.write(
        ledger_module.Ledger(_rows(study, "x", current, "dqnrepro", zoo.SEEDS[:-1]), empty), tmp_path
    )
    [(_, _, _, _, seeds)] = script.missing_cells(
        [task], {label}, [], rerun=False, steps=None, folder=tmp_path
    )
    assert seeds == [zoo.SEEDS[-1]]

    ledger_module.write(
        ledger_module.Ledger(_rows(study, "x", "0" * 16, "dqnrepro", zoo.SEEDS), empty), tmp_path
    )
    [(_, _, _, _, seeds)] = script.missing_cells(
        [task], {label}, [], rerun=False, steps=None, folder=tmp_path
    )
    assert seeds == zoo.SEEDS

    peer = zoo.peer_variant_hash("qrdqn", task.env_id)
    ledger_module.write(
        ledger_module.Ledger(_rows(study, "p", peer, "sb3-contrib", zoo.SEEDS), empty), tmp_path
    )
    assert script.missing_cells([task], set(), ["qrdqn"], rerun=False, steps=None, folder=tmp_path) == []
    assert len(script.missing_cells([task], set(), ["dqn"], rerun=False, steps=None, folder=tmp_path)) == 1


def test_a_row_too_long_for_this_machine_stands_as_not_run_here_with_its_estimate(monkeypatch):
    empty = ledger_module.Ledger(
        pd.DataFrame(columns=ledger_module.AGENT_COLUMNS), pd.DataFrame(columns=ledger_module.CURVE_COLUMNS)
    )
    monkeypatch.setitem(
        zoo.NOT_RUN_HERE, ("lunarlander", "lunarlander_rlzoo qr"), ("about 11 h here", "sbatch x")
    )
    section = zoo.render(empty)[0].split("## LunarLander-v3")[1]
    assert "- lunarlander_rlzoo qr: about 11 h here; on a Slurm cluster: `sbatch x`" in section
    missing = section.split("Not in the ledger yet")[1]
    assert "lunarlander_rlzoo qr:" not in missing and "lunarlander_rlzoo: 0 of 10 seeds" in missing
    script = _zoo_script()
    task = next(t for t in zoo.TASKS if t.name == "lunarlander")
    # rerun=True: every cell, whatever the committed ledger holds already
    labels = [
        cell[1] for cell in script.runnable_here(script.missing_cells([task], None, ["dqn"], True, None))
    ]
    assert "lunarlander_rlzoo qr" not in labels and "lunarlander_rlzoo" in labels  # left to a cluster


def test_the_zoo_page_shows_the_newest_settings_and_names_what_is_missing():
    task = next(t for t in zoo.TASKS if t.name == "acrobot")
    study = zoo.study_of(task)
    label, overrides = task.variants[0]
    old = _rows(study, zoo.variant_text(overrides), "a" * 16, "dqnrepro", zoo.SEEDS).assign(
        final_eval_mean=-500.0, finished_at="2026-01-01T00:00:00Z"
    )
    new = _rows(study, zoo.variant_text(overrides), "b" * 16, "dqnrepro", zoo.SEEDS[:4]).assign(
        final_eval_mean=-80.0
    )
    ledger = ledger_module.Ledger(pd.concat([old, new]), pd.DataFrame(columns=ledger_module.CURVE_COLUMNS))
    text, profiles = zoo.render(ledger)
    section = text.split("## Acrobot-v1")[1].split("## ")[0]
    [row] = [line for line in section.splitlines() if line.startswith(f"| {label} ")]
    assert "4/4 [51, 100]%" in row and "-80.0" in row  # only the new settings' 4 seeds
    assert (
        f'- {label}: 4 of 10 seeds; `python benchmarks/zoo.py --tasks acrobot --variants "{label}"' in section
    )
    assert "zoo-acrobot_profile" in profiles
    assert "No rows in the ledger yet." in text.split("## CartPole-v1")[1].split("## ")[0]


def test_the_zoo_page_states_the_whole_zoos_cost_estimated_and_measured():
    task = next(t for t in zoo.TASKS if t.name == "acrobot")
    study = zoo.study_of(task)
    label, overrides = task.variants[0]
    mine = _rows(study, zoo.variant_text(overrides), "a" * 16, "dqnrepro", zoo.SEEDS)
    mine.loc[mine.index[3], "wall_s"] = 600.0  # the two jobs ran side by side: the longest is the row's
    peer = _rows(
        study, "p", zoo.peer_variant_hash("dqn", task.env_id), "sb3", zoo.SEEDS
    )  # 10 x 60 s, 2 at a time
    ledger = ledger_module.Ledger(pd.concat([mine, peer]), pd.DataFrame(columns=ledger_module.CURVE_COLUMNS))
    recorded = pd.DataFrame(
        [
            {"task": "acrobot", "row": label, "seeds": 10, "estimate_min": 12.0},
            {"task": "acrobot", "row": "SB3 DQN (RL Zoo settings)", "seeds": 10, "estimate_min": 6.0},
            {"task": "mountaincar", "row": "mountaincar", "seeds": 10, "estimate_min": 42.0},
        ]
    ).assign(cpu_model="test CPU", cpu_cores=2, date="2026-12-22")
    page = zoo.render(ledger, recorded)[0]
    assert "Measured on test CPU, 2 cores (20 agents); core-hours" in page  # the count said once
    section = page.split("## What the zoo costs on this machine")[1]
    assert "trains 3 rows here in about 1.0 h of wall time" in section  # (12 + 6 + 42) min
    assert "on test CPU, 2 cores, 2026-12-22" in section
    hours_away = sum(zoo.not_run_here_hours(e) for e, _ in zoo.NOT_RUN_HERE.values())
    assert f"rows not run here would add about {hours_away:.0f} h" in section
    assert "| Acrobot-v1     | acrobot  " in section and "| 12.0 " in section and "| 10.0 " in section
    assert "| 6.0 " in section and "| 5.0 " in section  # the peer's 600 s over two lanes
    assert "Measured so far: 2 rows in 0.2 h (their estimates: 0.3 h for 2 of them)" in section
    assert "| mountaincar " in section and "not yet" in section
    trained = [(task, row) for row in zoo.rows_of(ledger, task) if len(row.agents) == len(zoo.SEEDS)]
    every_row_trained = "\n".join(zoo.cost_section(trained, recorded[recorded["task"] == "acrobot"]))
    assert "Measured all 2 rows in 0.2 h (their estimates: 0.3 h for 2 of them)" in every_row_trained
    nothing = zoo.render(ledger)[0]
    assert "No estimate recorded yet: `python benchmarks/zoo.py --plan --rerun --record`." in nothing


def test_the_zoo_reads_plan_trues_point_estimate():
    script = _zoo_script()
    assert script.plan_seconds("    one job: about 4.8 min (between 37 s and 9.0 min) (s: ...)") == 4.8 * 60
    assert script.plan_seconds("    one job: about 95 s (s: start-up 4)") == 95
    assert script.plan_seconds("    one job: about 2.5 h (between 1.0 h and 3.0 h)") == 2.5 * 3600
    assert math.isnan(script.plan_seconds("no estimate"))


def test_the_peers_without_their_libraries_are_refused_before_anything_runs(monkeypatch, capsys):
    """A careless `python benchmarks/zoo.py` outside `make zoo` (no bench extra): refused with what to
    install, not a traceback after the dqnrepro rows' pilots."""
    script = _zoo_script()
    real = importlib.util.find_spec
    monkeypatch.setattr(
        script.importlib.util,
        "find_spec",
        lambda name, *a: None if name in ("stable_baselines3", "sb3_contrib") else real(name, *a),
    )
    monkeypatch.setattr(sys, "argv", ["zoo.py", "--plan", "--tasks", "cartpole"])
    with pytest.raises(SystemExit) as refused:
        script.main()
    assert refused.value.code == 2
    said = capsys.readouterr().err
    assert "stable_baselines3, sb3_contrib not installed" in said and "--peers none" in said


# Each peer cell's hash, as the ledger (results/agents.csv) holds the seven trained here (LunarLander's
# QR-DQN is not run here): RL Zoo's settings read from analysis/zoo_hyperparams.yaml must hash to the
# cells already trained, or `make zoo` would take their rows as missing and train them again.
PEER_CELLS = {
    ("dqn", "CartPole-v1"): "976c3e222ade11c0",
    ("dqn", "Acrobot-v1"): "36cd5b8cf32ed0c0",
    ("dqn", "MountainCar-v0"): "e48438d683e92065",
    ("dqn", "LunarLander-v3"): "1c72a15cb88ed4c2",
    ("qrdqn", "CartPole-v1"): "adbcb41cf89ab53f",
    ("qrdqn", "Acrobot-v1"): "983fcbb27f27439c",
    ("qrdqn", "MountainCar-v0"): "1209ab2b44d2fb5b",
    ("qrdqn", "LunarLander-v3"): "a0abb2c3d8d0694e",
}


def test_rl_zoos_settings_read_from_their_yaml_are_its_published_numbers():
    assert {(algo, env) for algo, envs in zoo.RL_ZOO.items() for env in envs} == set(PEER_CELLS)
    for (algo, env), cell in PEER_CELLS.items():
        assert zoo.peer_variant_hash(algo, env) == cell, (algo, env)
    cartpole = zoo.RL_ZOO["dqn"]["CartPole-v1"]
    assert cartpole["learning_rate"] == 2.3e-3 and cartpole["batch_size"] == 64
    assert cartpole["policy_kwargs"] == {"net_arch": [256, 256]}
    mountaincar = zoo.RL_ZOO["qrdqn"]["MountainCar-v0"]
    assert mountaincar["learning_rate"] == 4e-3 and isinstance(mountaincar["learning_rate"], float)
    assert mountaincar["n_timesteps"] == 120_000 and isinstance(mountaincar["n_timesteps"], int)
    assert mountaincar["policy_kwargs"] == {"net_arch": [256, 256], "n_quantiles": 25}
    lunar = zoo.RL_ZOO["qrdqn"]["LunarLander-v3"]
    assert lunar["learning_rate"] == "lin_1.5e-3" and lunar["gamma"] == 0.995
    assert lunar["gradient_steps"] == -1 and lunar["policy_kwargs"]["n_quantiles"] == 170
    assert zoo.RL_ZOO["dqn"]["Acrobot-v1"]["exploration_final_eps"] == 0.1
    # the peers' constructors extend the policy_kwargs they are given: each call gets its own copy
    zoo.peer_settings("dqn", "CartPole-v1")["policy_kwargs"]["net_arch"].append(1)
    assert zoo.RL_ZOO["dqn"]["CartPole-v1"]["policy_kwargs"]["net_arch"] == [256, 256]
