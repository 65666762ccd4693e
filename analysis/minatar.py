"""MinAtar with PQN: the five games of the original MinAtar (Young & Tian 2019) trained by the
``minatar_pqn`` preset on seeds no search used, beside the published references; docs/minatar.md drawn
from the ledger's rows alone (``render``, called by ``analysis/pages.py``), its learning curves from
the periodic greedy evaluations the ledger keeps (``evals.csv``).

benchmarks/minatar_ledger.py trains what the ledger lacks of this table; this file says what the table is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.ledger import Ledger, machines, newest_settings
from analysis.statistics import bootstrap_ci, iqm

STUDY = "minatar-pqn"
SEEDS = list(range(1000, 1005))  # minatar_pqn's settings are purejaxql's: no search here used any seed
PRESET = "+experiment=minatar_pqn"
ESTIMATE_FILE = (
    "minatar_estimate.csv"  # each game's plan=true price of one seed (benchmarks/minatar_ledger.py)
)
ESTIMATE_COLUMNS = ["game", "estimate_min", "cpu_model", "cpu_cores", "date"]


@dataclass(frozen=True)
class Game:
    name: str  # the env option: env=minatar_<name>
    env_id: str
    title: str
    revisiting_rainbow: str  # Obando-Ceron & Castro 2021, 10M frames, DQN / Rainbow, read from its figure
    gymnax_ppo: str  # gymnax's README, PPO checkpoints at 10M steps

    @property
    def overrides(self) -> list[str]:
        # a game chosen on the command line starts from its env option's own settings (one env per
        # agent: config/choices.py), so the preset's 128 envs per agent are said again
        return [PRESET, f"env=minatar_{self.name}", "env.num_envs=128"]


GAMES = [
    Game("asterix", "MinAtar/Asterix-v1", "Asterix", "~28 / ~42", "15"),
    Game("breakout", "MinAtar/Breakout-v1", "Breakout", "~7.4 / ~11", "28"),
    Game("freeway", "MinAtar/Freeway-v1", "Freeway", "~60 / ~58", "58"),
    Game("seaquest", "MinAtar/Seaquest-v1", "Seaquest", "~5.5 / ~10", "not given"),
    Game("space_invaders", "MinAtar/SpaceInvaders-v1", "Space Invaders", "~34 / ~92", "131"),
]

REFERENCES = """\
What the references are, and where their envs differ from this one:
- **Revisiting Rainbow** (Obando-Ceron & Castro 2021): DQN and Rainbow at 10M frames on the original
  MinAtar, values read from its figure (approximate); its DQN is not PQN, so it is the scale, not a target.
- **gymnax PPO**: gymnax's README, PPO checkpoints at 10M steps with 64 envs, on gymnax's JAX port.
- **PQN** (Gallici et al. 2024, purejaxql): its MinAtar results are curves in a figure, with no value in
  the text; not quoted.
- The env here is the original MinAtar with sticky actions (p 0.1) and no episode cap; gymnax and purejaxql
  play their port without sticky actions and cut episodes at 1,000 steps, which caps Breakout and
  Space Invaders scores and makes Freeway's episodes shorter."""


def rows_of(ledger: Ledger, game: Game) -> pd.DataFrame:
    """The game's agents of the preset's newest settings."""
    a = ledger.agents
    return newest_settings(a[(a["study"] == STUDY) & (a["task"] == game.env_id)]).sort_values("seed")


def _iqm_ci(values: np.ndarray) -> str:
    low, high = bootstrap_ci((values,), iqm)
    interval = f" [{float(low):.1f}, {float(high):.1f}]" if np.isfinite(low) else ""
    return f"{float(iqm(values)):.1f}{interval}"


def eval_band(ledger: Ledger, rows: pd.DataFrame) -> pd.DataFrame:
    """IQM over the seeds of their periodic greedy evaluations, with its 95% bootstrap band, at each env
    step every seed evaluated at."""
    key = ["variant_hash", "seed", "numerics"]
    evals = ledger.evals.merge(rows[[*key, "study"]], on=["study", *key])
    if evals.empty:
        return pd.DataFrame(columns=["env_step", "iqm", "low", "high", "seeds"])
    table = evals.pivot_table(index="env_step", columns="seed", values="eval_mean").dropna()
    scores = table.to_numpy(dtype=float).T  # [seeds, points]
    low, high = bootstrap_ci((scores,), iqm)
    return pd.DataFrame(
        {"env_step": table.index.astype(int), "iqm": iqm(scores, axis=0), "low": low, "high": high}
    ).assign(seeds=scores.shape[0])


def _measured(rows: pd.DataFrame, estimate: pd.DataFrame, game: Game) -> str:
    wall = float(np.median(rows["wall_s"].astype(float))) / 60
    priced = estimate[estimate["game"] == game.name]
    said = f"{float(priced['estimate_min'].iloc[-1]):.0f} min" if not priced.empty else "not recorded"
    return f"{wall:.0f} min (plan=true: {said})"


def table(ledger: Ledger, estimate: pd.DataFrame) -> pd.DataFrame:
    lines = []
    for game in GAMES:
        rows = rows_of(ledger, game)
        if rows.empty:
            continue
        final = rows["final_eval_mean"].to_numpy(dtype=float)
        lines.append(
            {
                "game": game.title,
                "seeds": len(rows),
                "final greedy eval, IQM [95% CI]": _iqm_ci(final),
                "mean": f"{final.mean():.1f}",
                "per seed": ", ".join(f"{s}: {v:.1f}" for s, v in zip(rows["seed"], final, strict=True)),
                "core-h": f"{rows['core_s'].astype(float).sum() / 3600:.1f}",
                "wall per seed, median": _measured(rows, estimate, game),
            }
        )
    return pd.DataFrame(lines)


def _markdown(frame: pd.DataFrame) -> list[str]:
    header = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "---|" * len(frame.columns)
    return [header, rule, *("| " + " | ".join(str(v) for v in row) + " |" for row in frame.to_numpy())]


def read_estimate(folder: Path) -> pd.DataFrame:
    path = folder / ESTIMATE_FILE
    return pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=ESTIMATE_COLUMNS)


def render(ledger: Ledger, estimate: pd.DataFrame) -> tuple[str, pd.DataFrame]:
    """docs/minatar.md's text and its curves' data (docs/minatar_curves.csv, drawn beside it)."""
    found = table(ledger, estimate)
    trained = [g for g in GAMES if not rows_of(ledger, g).empty]
    bands = [eval_band(ledger, rows_of(ledger, g)).assign(game=g.title) for g in trained]
    curves = pd.concat(bands, ignore_index=True) if bands else pd.DataFrame()
    rows = pd.concat([rows_of(ledger, g) for g in trained]) if trained else ledger.agents.iloc[:0]
    missing = [g.title for g in GAMES if len(rows_of(ledger, g)) < len(SEEDS)]
    references = pd.DataFrame(
        [(g.title, g.revisiting_rainbow, g.gymnax_ppo) for g in GAMES],
        columns=["game", "Revisiting Rainbow DQN / Rainbow (10M frames)", "gymnax PPO (10M steps)"],
    )
    lines = [
        "# MinAtar with PQN: the five games, 10M env steps, beside the published numbers",
        "",
        "Generated by `make pages` from the ledger (`results/`); trained by `make minatar` "
        f"(`benchmarks/minatar_ledger.py`: `{PRESET} env=minatar_<game> env.num_envs=128`, one seed per "
        f"job, seeds {SEEDS[0]}-{SEEDS[-1]}, which no search used). Each agent: 10M env steps, a greedy "
        "evaluation of 30 episodes every 500k env steps and at the end.",
        "",
        *(_markdown(found) if not found.empty else ["No game trained yet."]),
        "",
        f"Still to train: {', '.join(missing)}." if missing else "Every game has its seeds.",
        "",
        f"Trained on: {machines(rows) if not rows.empty else 'nothing yet'}.",
        "",
        "Learning curves: the IQM over seeds of the periodic greedy evaluations (30 episodes each), with a "
        "95% bootstrap band: [minatar_curves.png](minatar_curves.png) (data: "
        "[minatar_curves.csv](minatar_curves.csv)).",
        "",
        "## The published numbers",
        "",
        *_markdown(references),
        "",
        REFERENCES,
        "",
    ]
    return "\n".join(lines), curves


def draw_curves(curves: pd.DataFrame, path: Path) -> None:
    """One panel per game: the seeds' IQM of the periodic greedy evaluations and its band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    games = list(dict.fromkeys(curves["game"])) if not curves.empty else []
    fig, axes = plt.subplots(1, max(1, len(games)), figsize=(3.2 * max(1, len(games)), 3), squeeze=False)
    for ax, game in zip(axes[0], games, strict=False):
        band = curves[curves["game"] == game]
        ax.plot(band["env_step"] / 1e6, band["iqm"], color="C0")
        ax.fill_between(band["env_step"] / 1e6, band["low"], band["high"], color="C0", alpha=0.25)
        ax.set_title(f"{game} (n={int(band['seeds'].iloc[0])})")
        ax.set_xlabel("env steps (M)")
    axes[0][0].set_ylabel("greedy eval, IQM over seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
