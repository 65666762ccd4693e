"""make pages: the results pages are what the committed ledger gives, and their numbers are the rows'."""

from __future__ import annotations

import pandas as pd
import pytest

from analysis import ledger as ledger_module
from analysis import pages
from analysis.ledger import AGENT_COLUMNS, CURVE_COLUMNS, Ledger
from analysis.statistics import wilson_interval


def _row(variant: str, seed: int, final: float, rate: float, steps_per_s: float) -> dict:
    row = dict.fromkeys(AGENT_COLUMNS, "")
    row.update(
        study="hand",
        variant_hash=variant,
        seed=seed,
        peer="dqnrepro",
        variant=f"+experiment=ablation_cartpole ablation={variant}",
        final_eval_mean=final,
        solved_score=475.0,
        success_rate=rate,
        env_steps=50_000,
        wall_s=50_000 / steps_per_s,
        cpu_model="A CPU",
        cpu_cores=2,
        code_commit="0123456789abcdef",
        finished_at=f"2026-12-2{seed}T00:00:00Z",
    )
    return row


def test_a_page_says_what_its_rows_hold(monkeypatch):
    rows = [
        _row("dqn", 0, 500.0, 0.1, 400.0),
        _row("dqn", 1, 100.0, 0.3, 380.0),
        _row("dqn", 2, 300.0, 0.2, 420.0),
        _row("per", 0, 500.0, 0.5, 300.0),
        _row("per", 1, 500.0, 0.5, 310.0),
        _row("per", 2, 480.0, 0.2, 290.0),
    ]
    ledger = Ledger(pd.DataFrame(rows, columns=AGENT_COLUMNS), pd.DataFrame(columns=CURVE_COLUMNS))
    page = pages.Page(
        "hand",
        "hand",
        "A hand-made page",
        ("a command",),
        "What it is.",
        "ablation",
        (("dqn", "DQN"), ("per", "+ PER")),
    )
    text, profile = pages.render(ledger, page)
    table = pages.variant_table(pages.rows_by_variant(ledger, page)).set_index("variant")
    assert table.loc["DQN", "final eval mean"] == "300.0" and table.loc["+ PER", "final eval mean"] == "493.3"
    low, high = wilson_interval(1, 3)  # DQN: one of its three final evals (500) reached 475
    assert table.loc["DQN", "solved [95% Wilson]"] == f"1/3 [{100 * low:.0f}, {100 * high:.0f}]%"
    assert table.loc["+ PER", "solved [95% Wilson]"].startswith("3/3 ")
    assert table.loc["DQN", "success rate % [95% CI]"].startswith("20.0 [")  # mean of 10, 30, 20
    assert (
        table.loc["DQN", "env steps/s per agent"] == "400"
        and table.loc["+ PER", "env steps/s per agent"] == "300"
    )
    # P(PER > DQN): of the 9 pairs, PER wins 500>100, 500>300 (twice each), 480>100, 480>300; ties 500=500 x2
    assert "| + PER | 0.78 [" in text  # (6 + 2 * 0.5) / 9
    assert "measured 2026-12-20 to 2026-12-22" in text and "A CPU, 2 cores (6 agents)" in text
    assert "code 0123456789" in text and "seeds 0-2 per variant" in text
    assert set(profile["variant"]) == {"DQN", "+ PER"} and profile["fraction"].between(0, 1).all()
    other = Ledger(ledger.agents.assign(variant="+experiment=x ablation=nstep3"), ledger.curves)
    with pytest.raises(ValueError, match=r"rows of variants \['nstep3'\] that the page does not name"):
        pages.render(other, page)


def test_a_page_shows_each_variants_newest_settings_only():
    """An ablation rerun after its preset changed: the old settings' rows stay in the ledger, the page
    reads the new ones (the hash of each variant's newest row)."""
    old = [
        {**_row("dqn", s, 100.0, 0.1, 400.0), "variant_hash": "old", "finished_at": "2026-12-01"}
        for s in (0, 1)
    ]
    new = [{**_row("dqn", s, 500.0, 0.1, 400.0), "variant_hash": "new"} for s in (0, 1, 2)]
    ledger = Ledger(pd.DataFrame(old + new, columns=AGENT_COLUMNS), pd.DataFrame(columns=CURVE_COLUMNS))
    page = pages.Page("hand", "hand", "A page", ("a command",), "What it is.", "ablation", (("dqn", "DQN"),))
    [rows] = pages.rows_by_variant(ledger, page).values()
    assert list(rows["variant_hash"]) == ["new"] * 3
    assert pages.variant_table({"DQN": rows}).set_index("variant").loc["DQN", "final eval mean"] == "500.0"


def test_the_committed_pages_are_what_the_committed_ledger_gives():
    """make pages on a fresh clone changes nothing: every page whose study is in the ledger is compared."""
    ledger = ledger_module.read()
    generated = pages.generate(draw=False)
    for page in pages.PAGES:
        assert not ledger.study(page.study).agents.empty, f"{page.study} has no rows in results/"
    assert generated
    for path, text in generated.items():
        assert path.read_text() == text, f"{path.name} differs from what the ledger gives: run make pages"


@pytest.mark.parametrize(
    "column, value, said",
    [
        ("numerics", "abc", "column numerics: 'abc' is not a whole number"),
        ("final_eval_mean", "nan", "column final_eval_mean"),
        ("seed", "1.5", "column seed: '1.5' is not a whole number"),
        ("cell", None, "a second row for the cell"),
        ("variant", "+experiment=ablation_cartpole ablation=no_such_ingredient", "does not name"),
    ],
)
def test_a_crafted_ledger_is_refused_naming_file_line_and_column_and_nothing_is_written(
    tmp_path, column, value, said
):
    import shutil
    import subprocess
    import sys

    from analysis import ledger as ledger_module
    from conftest import ROOT, subprocess_env

    folder = tmp_path / "results"
    folder.mkdir()
    for name in (ledger_module.AGENTS, ledger_module.CURVES):
        shutil.copy(ledger_module.LEDGER / name, folder / name)
    agents = pd.read_csv(folder / ledger_module.AGENTS, dtype=str, keep_default_na=False)
    first = agents.index[agents["study"] == "ablation_cartpole"][0]
    if column == "cell":
        agents = pd.concat([agents, agents.loc[[first]]], ignore_index=True)
    else:
        agents.loc[first, column] = value
    agents.to_csv(folder / ledger_module.AGENTS, index=False, lineterminator="\n")
    docs_before = {p.name: p.read_bytes() for p in (ROOT / "docs").glob("*.md")}
    done = subprocess.run(
        [sys.executable, "-m", "analysis.pages", "--ledger", str(folder)],
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 2 and said in done.stderr and "Traceback" not in done.stderr, done.stderr[
        -1500:
    ]
    assert {p.name: p.read_bytes() for p in (ROOT / "docs").glob("*.md")} == docs_before


def test_text_from_the_ledger_is_escaped_in_the_pages(tmp_path):
    from analysis import ledger as ledger_module
    from analysis.pages import _safe_text

    led = ledger_module.read()
    led.agents.loc[led.agents.index[0], "cpu_model"] = "<script>alert(1)</script> | x"
    safe = _safe_text(led)
    assert safe.agents.iloc[0]["cpu_model"] == "&lt;script&gt;alert(1)&lt;/script&gt; &#124; x"
