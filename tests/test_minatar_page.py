"""docs/minatar.md from the ledger: each game's final greedy evaluations (IQM with its interval, the mean,
every seed), its cost and wall time beside its plan=true price, what is still to train, and learning
curves from the periodic evaluations, checked on hand-worked rows."""

from __future__ import annotations

import pandas as pd

from analysis import minatar
from analysis.ledger import AGENT_COLUMNS, CURVE_COLUMNS, EVAL_COLUMNS, Ledger

BREAKOUT = minatar.GAMES[1]


def _agent(seed: int, final: float, wall_s: float) -> dict:
    row = dict.fromkeys(AGENT_COLUMNS, "")
    row.update(
        study=minatar.STUDY,
        variant_hash="b" * 16,
        seed=seed,
        peer="dqnrepro",
        numerics=2,
        task=BREAKOUT.env_id,
        variant=" ".join(BREAKOUT.overrides),
        final_eval_mean=final,
        wall_s=wall_s,
        core_s=wall_s,
        cpu_model="A CPU",
        cpu_cores=2,
        finished_at=f"2026-12-2{seed - 1000}T00:00:00Z",
    )
    return row


def _ledger() -> Ledger:
    agents = [_agent(1000 + i, final, 600.0 * (i + 1)) for i, final in enumerate([1.0, 2.0, 3.0, 4.0, 50.0])]
    # periodic evaluations: every seed at 500k and 1M; seed 1004 alone at 1.5M (not a point of the curve)
    evals = [
        {**_cell(a), "env_step": s, "eval_mean": v}
        for a, values in zip(agents, [(0, 1), (0, 2), (1, 3), (1, 4), (2, 9)], strict=True)
        for s, v in zip((500_000, 1_000_000), values, strict=True)
    ] + [{**_cell(agents[-1]), "env_step": 1_500_000, "eval_mean": 30.0}]
    return Ledger(
        pd.DataFrame(agents, columns=AGENT_COLUMNS),
        pd.DataFrame(columns=CURVE_COLUMNS),
        pd.DataFrame(evals, columns=EVAL_COLUMNS),
    )


def _cell(agent: dict) -> dict:
    return {k: agent[k] for k in ("study", "variant_hash", "seed", "peer", "numerics")}


def test_a_games_row_says_what_its_seeds_hold():
    estimate = pd.DataFrame(
        [{"game": "breakout", "estimate_min": 31.0, "cpu_model": "A CPU", "cpu_cores": 2}]
    )
    text, curves = minatar.render(_ledger(), estimate)
    row = minatar.table(_ledger(), estimate).set_index("game").loc["Breakout"]
    # IQM of 1, 2, 3, 4, 50: the middle half (25% off each end: one value) is 2, 3, 4 -> 3.0
    assert row["final greedy eval, IQM [95% CI]"].startswith("3.0 [") and row["mean"] == "12.0"
    assert row["per seed"] == "1000: 1.0, 1001: 2.0, 1002: 3.0, 1003: 4.0, 1004: 50.0"
    assert row["core-h"] == f"{600 * 15 / 3600:.1f}"  # 600 + 1200 + ... + 3000 s
    assert row["wall per seed, median"] == "30 min (plan=true: 31 min)"  # the median seed's 1,800 s
    assert "Still to train: Asterix, Freeway, Seaquest, Space Invaders." in text
    assert "A CPU, 2 cores (5 agents)" in text and "~7.4 / ~11" in text
    # the curve: every seed's evaluations at 500k and 1M (1.5M has one seed only), IQM over the five
    assert curves["env_step"].tolist() == [500_000, 1_000_000]
    # 500k: 0, 0, 1, 1, 2 -> the middle 0, 1, 1 -> 2/3; 1M: 1, 2, 3, 4, 9 -> 2, 3, 4 -> 3
    assert curves["iqm"].tolist() == [2 / 3, 3.0] and set(curves["seeds"]) == {5}
    assert (curves["low"] <= curves["iqm"]).all() and (curves["iqm"] <= curves["high"]).all()


def test_the_runner_trains_only_the_cells_the_ledger_lacks(tmp_path):
    import sys

    from analysis import ledger as ledger_module
    from conftest import ROOT, compose_config
    from dqnrepro import NUMERICS_REVISION
    from dqnrepro.config.trained import trained_config

    sys.path.insert(0, str(ROOT / "benchmarks"))
    import minatar_ledger as runner  # benchmarks/minatar_ledger.py

    todo = runner.missing(minatar.GAMES, tmp_path)
    assert len(todo) == 5 * len(minatar.SEEDS) and len({vh for _, vh, _ in todo}) == 5  # a hash per game
    for game in minatar.GAMES:  # each game as the preset trains Breakout: 128 envs per agent
        cfg = trained_config(compose_config(game.overrides), game.overrides).composed  # as a job builds it
        assert cfg.env.id == game.env_id and cfg.env.num_envs == 128 and cfg.eval.envs == 30
    breakout_hash = next(vh for game, vh, _ in todo if game is BREAKOUT)
    done = [
        {**_agent(s, 1.0, 60.0), "variant_hash": breakout_hash, "numerics": NUMERICS_REVISION}
        for s in (1000, 1003)
    ]
    ledger_module.write(
        Ledger(pd.DataFrame(done, columns=AGENT_COLUMNS), pd.DataFrame(columns=CURVE_COLUMNS)), tmp_path
    )
    left = [seed for game, _, seed in runner.missing([BREAKOUT], tmp_path)]
    assert left == [1001, 1002, 1004]


def test_a_finished_cell_goes_into_the_ledger_with_its_periodic_evaluations(train, store_uri, tmp_path):
    import sys

    from analysis import ledger as ledger_module
    from conftest import ROOT, SMOKE

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from zoo import append_to_ledger, variant_hash_of

    args = [*SMOKE, "+experiment=cartpole_corrected", "eval.every_env_steps=100"]
    train([*args, "num_seeds=2"], study="cell-evals")
    vh = variant_hash_of(args)
    assert append_to_ledger(store_uri, "cell-evals", vh, [1], "dqnrepro", tmp_path) == 1  # seed 1 alone
    back = ledger_module.read(tmp_path)
    assert back.agents["seed"].tolist() == [1] and set(back.curves["seed"]) == {1}
    assert back.evals["seed"].tolist() == [1, 1, 1, 1]  # 100, 200, 300 and the final one at 300
    assert back.evals["env_step"].tolist() == [100, 200, 300, 300]
