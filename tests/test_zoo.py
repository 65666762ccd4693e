"""`make zoo` from the ledger: it trains only the cells the ledger lacks, and docs/zoo.md lists what is
missing with the command that trains it."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pandas as pd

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
    monkeypatch.setitem(zoo.NOT_RUN_HERE, ("lunarlander", "lunarlander qr"), ("about 11 h here", "sbatch x"))
    section = zoo.render(empty)[0].split("## LunarLander-v3")[1]
    assert "- lunarlander qr: about 11 h here; on a Slurm cluster: `sbatch x`" in section
    missing = section.split("Not in the ledger yet")[1]
    assert "lunarlander qr:" not in missing and "lunarlander_200k: 0 of 10 seeds" in missing
    script = _zoo_script()
    task = next(t for t in zoo.TASKS if t.name == "lunarlander")
    labels = [
        cell[1] for cell in script.runnable_here(script.missing_cells([task], None, ["dqn"], False, None))
    ]
    assert "lunarlander qr" not in labels and "lunarlander" in labels  # make zoo leaves it to a cluster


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


def test_the_presets_as_they_are_still_hash_to_the_ledgers_rows():
    """Behaviour is a contract: a new config key at its default (smoke, eval.keep_best) leaves every
    preset's settings hash as the committed ledger knows it, so nothing counts as missing for it."""
    script = _zoo_script()
    ledger = ledger_module.read(ledger_module.LEDGER)
    known = set(ledger.agents["variant_hash"])
    for task in zoo.TASKS:
        study = zoo.study_of(task)
        for _, overrides in task.variants:
            trained = ledger.agents[
                (ledger.agents["study"] == study) & (ledger.agents["variant"] == zoo.variant_text(overrides))
            ]
            if not trained.empty:
                assert script.variant_hash_of(overrides) in known, (task.name, overrides)
