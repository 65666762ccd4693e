"""The classic-control zoo: its tasks, the variants of each side (dqnrepro's presets; Stable-Baselines3's
DQN and sb3-contrib's QR-DQN with RL Baselines3 Zoo's tuned settings), RL Zoo's published numbers, and
docs/zoo.md drawn from the ledger's rows alone (``render``, called by ``analysis/pages.py``).

benchmarks/zoo.py trains what the ledger lacks of this table; this file says what the table is.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from analysis.ledger import Ledger, machines, newest_settings
from analysis.statistics import bootstrap_ci, iqm, performance_profile, wilson_interval

SEEDS = list(range(1000, 1010))  # disjoint from every search's and check's seeds (presets' headers)
EVAL_EPISODES = 10

# RL Baselines3 Zoo's tuned settings, by algorithm (dqn, qrdqn) and Gymnasium id: data, in
# zoo_hyperparams.yaml beside this file (shipped with the package).
HYPERPARAMS = Path(__file__).with_name("zoo_hyperparams.yaml")


def read_rl_zoo(path: Path = HYPERPARAMS) -> dict[str, dict[str, dict[str, Any]]]:
    """RL Zoo's settings as plain dicts (what the peers' constructors are given)."""
    return cast(dict, OmegaConf.to_container(OmegaConf.load(path)))


RL_ZOO = read_rl_zoo()


@dataclass
class Task:
    name: str
    env_id: str
    solved: float  # Gymnasium's reward_threshold
    published: dict[str, str]  # RL Zoo's benchmark.md: mean +- std of its one run, by algorithm
    published_mean: dict[str, float]
    variants: list[tuple[str, list[str]]] = field(default_factory=list)  # dqnrepro: (name, overrides)


TASKS = [
    Task(
        "cartpole",
        "CartPole-v1",
        475,
        {"dqn": "500.0 +- 0.0", "qrdqn": "500.0 +- 0.0"},
        {"dqn": 500.0, "qrdqn": 500.0},
        [
            ("cartpole", ["+experiment=cartpole"]),
            ("cartpole_corrected", ["+experiment=cartpole_corrected"]),
            ("cartpole_tuned", ["+experiment=cartpole_tuned"]),
            ("rainbow_cartpole", ["+experiment=rainbow_cartpole"]),
            (
                "cartpole_corrected qr",
                ["+experiment=cartpole_corrected", "learner=qr", "learner.num_quantiles=10"],
            ),
        ],
    ),
    Task(
        "acrobot",
        "Acrobot-v1",
        -100,
        {"dqn": "-76.6 +- 11.8", "qrdqn": "-69.1 +- 10.0"},
        {"dqn": -76.6, "qrdqn": -69.1},
        [
            ("acrobot", ["+experiment=acrobot"]),
            ("acrobot qr", ["+experiment=acrobot", "learner=qr", "learner.num_quantiles=25"]),
        ],
    ),
    Task(
        "mountaincar",
        "MountainCar-v0",
        -110,
        {"dqn": "-100.8 +- 9.9", "qrdqn": "-106.0 +- 15.5"},
        {"dqn": -100.8, "qrdqn": -106.0},
        [
            ("mountaincar", ["+experiment=mountaincar"]),
            ("mountaincar qr", ["+experiment=mountaincar", "learner=qr", "learner.num_quantiles=25"]),
        ],
    ),
    Task(
        "lunarlander",
        "LunarLander-v3",
        200,
        {"dqn": "154.4 +- 79.2 (v2)", "qrdqn": "70.2 +- 225.5 (v2)"},
        {"dqn": 154.4, "qrdqn": 70.2},
        [
            ("lunarlander", ["+experiment=lunarlander"]),
            ("lunarlander_rlzoo", ["+experiment=lunarlander_rlzoo"]),
            (
                "lunarlander_rlzoo qr",
                ["+experiment=lunarlander_rlzoo", "learner=qr", "learner.num_quantiles=170"],
            ),
        ],
    ),
]


# the peer's sides: ledger ``peer`` and the row's name, by algorithm
PEERS = {
    "dqn": ("sb3", "SB3 DQN (RL Zoo settings)"),
    "qrdqn": ("sb3-contrib", "sb3-contrib QR-DQN (RL Zoo settings)"),
}
PROFILE_TAUS = 101

# Rows too long for this machine: (task, row) -> (the estimate, measured how and where; the command that
# runs it on a Slurm cluster). docs/zoo.md lists them as "not run here", not as missing; a row of this
# table that the ledger holds (trained elsewhere and exported, `make ledger`) is shown as measured.
SLURM = "hydra/launcher=submitit_slurm hydra.launcher.timeout_min=1800 resume=auto"
NOT_RUN_HERE: dict[tuple[str, str], tuple[str, str]] = {
    ("lunarlander", "lunarlander_rlzoo qr"): (
        "about 20.9 h for the row (2 jobs of 5 seeds at once; learning 75.0 ks of each job: 170 quantiles, "
        "RL Zoo's update per env step), plan=true on AMD EPYC, 2 cores, 2026-12-22",
        "python -m dqnrepro.train -m +experiment=lunarlander_rlzoo learner=qr learner.num_quantiles=170 "
        f"seed=1000,1005 num_seeds=5 study=zoo-lunarlander {SLURM}; then make ledger STUDY=zoo-lunarlander",
    ),
    ("lunarlander", "sb3-contrib QR-DQN (RL Zoo settings)"): (
        "about 64 h for the row (12.7 h per seed, 2 at a time: the previous round measured 5,623 of its 100k "
        "env steps in 43 min on this kind of machine; train_freq 256 with an update per env step)",
        "srun --cpus-per-task=2 --time=72:00:00 python benchmarks/zoo.py --tasks lunarlander --variants none "
        "--peers qrdqn --long --store <the cluster's store>; then make ledger STUDY=zoo-lunarlander",
    ),
}


# `python benchmarks/zoo.py --plan --rerun --record` writes every row's estimate from an empty ledger
# here, in the ledger's folder: task, row, seeds, estimate_min (wall, both cores), cpu_model, cpu_cores, date
ESTIMATE_FILE = "zoo_estimate.csv"
ESTIMATE_COLUMNS = ["task", "row", "seeds", "estimate_min", "cpu_model", "cpu_cores", "date"]


def read_estimate(folder: Path) -> pd.DataFrame:
    path = folder / ESTIMATE_FILE
    return pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=ESTIMATE_COLUMNS)


def study_of(task: Task) -> str:
    return f"zoo-{task.name}"


def variant_text(overrides: list[str]) -> str:
    """The ``variant`` tag dqnrepro gives these overrides' runs (``dqnrepro.job.variant_of``: sorted)."""
    return " ".join(sorted(overrides))


def peer_settings(algo: str, env_id: str, steps: int | None = None) -> dict:
    """RL Zoo's settings; ``steps`` env steps instead of its budget when given (to check the script)."""
    # a deep copy: the algorithms add entries to the policy_kwargs they are given
    return copy.deepcopy({**RL_ZOO[algo][env_id], **({"n_timesteps": steps} if steps else {})})


def peer_variant_hash(algo: str, env_id: str, steps: int | None = None) -> str:
    """A peer's cell: its algorithm, task and every setting (a change of them is a new cell)."""
    settings = json.dumps({"algo": algo, "env": env_id, **peer_settings(algo, env_id, steps)}, sort_keys=True)
    return hashlib.sha256(settings.encode()).hexdigest()[:16]


def peer_variant(algo: str) -> str:
    return PEERS[algo][1]


# ---------------------------------------------------------------- docs/zoo.md from the ledger
@dataclass
class Row:
    label: str
    side: str  # dqnrepro, sb3, sb3-contrib
    algo: str  # dqn | qrdqn: which of RL Zoo's published numbers it stands beside
    agents: pd.DataFrame  # its ledger rows (empty: not trained yet)
    make: str  # what `make zoo` is told to train it


def _algo(overrides: list[str]) -> str:
    return "qrdqn" if any(o in ("learner=qr",) for o in overrides) else "dqn"


def rows_of(ledger: Ledger, task: Task) -> list[Row]:
    a = ledger.study(study_of(task)).agents
    rows = []
    for label, overrides in task.variants:
        mine = a[(a["peer"] == "dqnrepro") & (a["variant"] == variant_text(overrides))]
        make = f'python benchmarks/zoo.py --tasks {task.name} --variants "{label}" --peers none'
        rows.append(Row(label, "dqnrepro", _algo(overrides), newest_settings(mine), make))
    for algo, (peer, name) in PEERS.items():
        theirs = a[(a["peer"] == peer) & (a["variant_hash"] == peer_variant_hash(algo, task.env_id))]
        rows.append(
            Row(
                name,
                peer,
                algo,
                theirs,
                f"python benchmarks/zoo.py --tasks {task.name} --variants none --peers {algo}",
            )
        )
    return rows


def _iqm_ci(final: np.ndarray) -> str:
    low, high = bootstrap_ci((final,), iqm)
    return f"{float(iqm(final)):.1f} [{float(low):.1f}, {float(high):.1f}]"


def _time_to_solve(d: pd.DataFrame) -> str:
    t = d.loc[d["solved"].astype(str) == "True", "time_to_solve_core_s"].dropna().to_numpy(dtype=float)
    if not len(t):
        return "n/a"
    q1, q2, q3 = np.percentile(t, [25, 50, 75])
    return f"{q2:.0f} [{q1:.0f}, {q3:.0f}]"


def table(task: Task, rows: list[Row]) -> pd.DataFrame:
    out = []
    for row in rows:
        d = row.agents
        if d.empty:
            continue
        final = d["final_eval_mean"].to_numpy(dtype=float)
        k = int((final >= task.solved).sum())
        low, high = wilson_interval(k, len(final))
        value = float(iqm(final))
        out.append(
            {
                "variant": row.label,
                "seeds": len(d),
                "env steps (median)": f"{d['env_steps'].median():,.0f}",
                "solved [95% Wilson]": f"{k}/{len(final)} [{100 * low:.0f}, {100 * high:.0f}]%",
                "final eval IQM [95% CI]": _iqm_ci(final),
                "mean": f"{final.mean():.1f}",
                "RL Zoo published": task.published[row.algo],
                "IQM - RL Zoo": f"{value - task.published_mean[row.algo]:+.1f}",
                "core-s per seed": f"{d['core_s'].median():.0f}",
                "time to solve, core-s: median [IQR]": _time_to_solve(d),
            }
        )
    return pd.DataFrame(out)


def profile_data(rows: list[Row]) -> pd.DataFrame:
    trained = [r for r in rows if not r.agents.empty]
    if not trained:
        return pd.DataFrame(columns=["variant", "runs", "tau", "fraction", "low", "high"])
    scores = pd.concat([r.agents for r in trained])["final_eval_mean"].to_numpy(dtype=float)
    taus = np.linspace(scores.min(), scores.max(), PROFILE_TAUS)
    tables = [
        performance_profile(r.agents["final_eval_mean"].to_numpy(dtype=float), taus).assign(
            variant=r.label, runs=len(r.agents)
        )
        for r in trained
    ]
    return pd.concat(tables, ignore_index=True)[["variant", "runs", "tau", "fraction", "low", "high"]]


def measured_minutes(row: Row) -> float:
    """A row's wall minutes as `make zoo` runs it, from its ledger rows: dqnrepro's two jobs of half the
    seeds side by side (its longest agent's wall), the peer's runs two at a time (half their sum)."""
    wall = row.agents["wall_s"].to_numpy(dtype=float)
    return float(wall.max() if row.side == "dqnrepro" else wall.sum() / 2) / 60


def not_run_here_hours(estimate: str) -> float:
    found = re.search(r"about ([0-9.]+) h", estimate)
    return float(found.group(1)) if found else float("nan")


def cost_section(all_rows: list[tuple[Task, Row]], estimate: pd.DataFrame) -> list[str]:
    """What the whole zoo costs here: each row's estimate from an empty ledger beside what it took."""
    lines = ["## What the zoo costs on this machine", ""]
    away = [(t, r) for t, r in all_rows if (t.name, r.label) in NOT_RUN_HERE and len(r.agents) < len(SEEDS)]
    away_h = sum(not_run_here_hours(NOT_RUN_HERE[(t.name, r.label)][0]) for t, r in away)
    if estimate.empty:
        lines.append("No estimate recorded yet: `python benchmarks/zoo.py --plan --rerun --record`.")
    else:
        first = estimate.iloc[0]
        lines.append(
            f"From an empty ledger, `make zoo` trains {len(estimate)} rows here in about "
            f"{estimate['estimate_min'].sum() / 60:.1f} h of wall time, both cores busy (`python "
            f"benchmarks/zoo.py --plan --rerun --record` on {first['cpu_model']}, "
            f"{first['cpu_cores']} cores, {first['date']}: plan=true for dqnrepro's rows, a timed pilot "
            "for the peer's); the "
            f"{len(away)} rows not run here would add about {away_h:.0f} h. A second `make zoo` with "
            "nothing missing trains nothing."
        )
    lines.append("")
    table = []
    for task, row in all_rows:
        if (task.name, row.label) in NOT_RUN_HERE and row.agents.empty:
            continue
        e = estimate[(estimate["task"] == task.name) & (estimate["row"] == row.label)]
        full = len(row.agents) >= len(SEEDS)
        table.append(
            {
                "task": task.env_id,
                "row": row.label,
                "estimate, min": f"{e['estimate_min'].iloc[0]:.1f}" if len(e) else "n/a",
                "measured, min": f"{measured_minutes(row):.1f}" if full else "not yet",
                "measured on": machines(row.agents) if full else "",
            }
        )
    done = [t for t in table if t["measured, min"] != "not yet"]
    measured = [float(t["measured, min"]) for t in done]
    estimated = [float(t["estimate, min"]) for t in done if t["estimate, min"] != "n/a"]
    lines += [pd.DataFrame(table).to_markdown(index=False), ""]
    so_far = "so far:" if len(done) < len(table) else "all"
    lines.append(
        f"Measured {so_far} {len(measured)} rows in {sum(measured) / 60:.1f} h (their estimates: "
        f"{sum(estimated) / 60:.1f} h for {len(estimated)} of them). Measured: a row's wall time as "
        "`make zoo` runs it, from the ledger (dqnrepro's two jobs side by side: its longest agent; the "
        "peer's runs two at a time: half their sum)."
    )
    return lines + [""]


def render(ledger: Ledger, recorded: pd.DataFrame | None = None) -> tuple[str, dict[str, pd.DataFrame]]:
    """docs/zoo.md and each task's profile data (by file stem), from the ledger's rows alone (and the
    recorded estimate of the whole zoo, ``read_estimate``)."""
    sections: list[str] = []
    profiles: dict[str, pd.DataFrame] = {}
    everything = []
    all_rows: list[tuple[Task, Row]] = []
    for task in TASKS:
        rows = rows_of(ledger, task)
        all_rows += [(task, r) for r in rows]
        everything += [r.agents for r in rows if not r.agents.empty]
        sections += [f"## {task.env_id}", ""]
        found = table(task, rows)
        sections += [found.to_markdown(index=False) if len(found) else "No rows in the ledger yet.", ""]
        away = [r for r in rows if len(r.agents) < len(SEEDS) and (task.name, r.label) in NOT_RUN_HERE]
        if away:
            sections.append("Not run here (hours of both cores on this machine; each estimate from a pilot):")
            sections.append("")
            for r in away:
                estimate, command = NOT_RUN_HERE[(task.name, r.label)]
                sections.append(f"- {r.label}: {estimate}; on a Slurm cluster: `{command}`")
            sections.append("")
        missing = [r for r in rows if len(r.agents) < len(SEEDS) and r not in away]
        if missing:
            sections.append("Not in the ledger yet (the command trains what is missing, nothing else):")
            sections.append("")
            sections += [f"- {r.label}: {len(r.agents)} of {len(SEEDS)} seeds; `{r.make}`" for r in missing]
            sections.append("")
        profile = profile_data(rows)
        if len(profile):
            stem = f"zoo-{task.name}_profile"
            profiles[stem] = profile
            sections += [f"![Performance profile on {task.env_id}]({stem}.png)", ""]
            sections += [f"The profile's data: [{stem}.csv]({stem}.csv).", ""]
    agents = pd.concat(everything) if everything else pd.DataFrame(columns=ledger.agents.columns)
    measured = (
        f"Measured on {machines(agents)}; core-hours {agents['core_s'].sum() / 3600:.1f}."
        if len(agents)
        else "Nothing measured yet."
    )
    header = [
        "# The classic-control zoo: dqnrepro beside Stable-Baselines3 with RL Zoo's settings",
        "",
        "Generated by `make pages` from the ledger (`results/`, studies `zoo-<task>`); do not edit by hand. "
        "`make zoo` trains the cells the ledger lacks (seeds "
        f"{SEEDS[0]}-{SEEDS[-1]}, disjoint from every search's), appends them and regenerates this page.",
        "",
        f"Both sides train the same seeds and budgets and evaluate the greedy policy for {EVAL_EPISODES} "
        "episodes at the end. Solved: a final eval >= Gymnasium's reward_threshold, with a 95% Wilson "
        "interval; IQM intervals: 95% percentile bootstrap over the seeds. RL Zoo's published numbers "
        "(benchmark.md of rl-baselines3-zoo) are one run each, mean +- std of its evaluation episodes; "
        "LunarLander's are for v2, here v3. `core-s per seed`: the median over seeds of an agent's share "
        "of its job's CPU seconds (dqnrepro: K agents share a process; the peer: one process per seed, "
        "one core). `time to solve`: over the solved seeds, the core seconds until an agent's first "
        "periodic greedy evaluation at the threshold, or its whole run where it had no periodic evaluation "
        "(n/a: the peer logs none). `env steps`: what an agent trained, its budget unless it stopped when "
        "solved.",
        "",
        measured,
        "",
    ]
    costs = cost_section(all_rows, pd.DataFrame(columns=ESTIMATE_COLUMNS) if recorded is None else recorded)
    return "\n".join(header + sections + costs), profiles
