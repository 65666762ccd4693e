"""The results ledger: every trained agent that a page of docs quotes, as plain CSV in the repository.

An MLflow store is a build output (the next checkout starts without it); the ledger is what lasts. One
row per trained agent in ``results/agents.csv`` (study, task, preset, variant and its hash, seed, peer,
learner, budget, code commit, CPU, final greedy evaluation, solved, time to solve, the share of training
episodes at the env's maximum score, env steps, wall and core seconds), each agent's learning curve
thinned to at most ``CURVE_POINTS`` points in ``results/curves.csv``, and its periodic greedy
evaluations (``eval.every_env_steps``: env step, mean return) in ``results/evals.csv``. Written from a
store by one command, read back without MLflow:

    python -m analysis.ledger export --study zoo-cartpole [--store sqlite:///mlflow.db] [--ledger results]
    python -m analysis.ledger show [--ledger results]

A cell is (study, variant_hash, seed, peer, numerics): ``variant_hash`` is the hash of the resolved
settings that change an agent's numbers (``dqnrepro.identity.variant_hash``), so a preset whose settings
change never keeps its old rows under the new settings, and ``numerics`` the code's revision of its
numbers (``dqnrepro.NUMERICS_REVISION``), raised by a change that makes presets train differently;
exporting a cell again replaces its row. Timings carry their
machine (``cpu_model``, ``cpu_cores``): rows of two machines can be pooled, never confused.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import fcntl
import hashlib
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pandas as pd

from dqnrepro.errors import ConfigError
from dqnrepro.files import check_user_file

ROOT = Path(__file__).resolve().parents[1]
LEDGER = ROOT / "results"
AGENTS, CURVES, EVALS = "agents.csv", "curves.csv", "evals.csv"
CURVE_POINTS = 100  # per agent: enough for the curve and profile figures, small enough for git
LEDGER_MAX_BYTES = 512 * 2**20  # a ledger of every study so far is a few MiB
MOVING_AVERAGE = 100  # episodes: each curve point is the mean of the last 100 episodes' returns
# a cell: the study, the settings (their hash), the seed, who trained it, and the revision of the numbers
# the code computes (dqnrepro.NUMERICS_REVISION; 1 for runs from before it was tagged)
KEY = ["study", "variant_hash", "seed", "peer", "numerics"]

AGENT_COLUMNS = [
    *KEY,
    "task",
    "preset",
    "variant",
    "learner",
    "budget_env_steps",
    "budget_episodes",
    "final_eval_mean",
    "final_eval_std",
    "eval_episodes",
    "solved_score",
    "solved",
    "time_to_solve_env_steps",
    "time_to_solve_wall_s",
    "time_to_solve_core_s",
    "episodes",
    "success_score",
    "success_rate",
    "last100_mean",
    "env_steps",
    "wall_s",
    "core_s",
    "code_commit",
    "code_dirty",
    "cpu_model",
    "cpu_cores",
    "run_id",
    "finished_at",
    "plugins",  # the installed plugins whose components trained it (JSON: distribution -> version, commit)
]
CURVE_COLUMNS = [*KEY, "episode", "env_step", "return_mean100"]
EVAL_COLUMNS = [*KEY, "env_step", "eval_mean"]  # each periodic greedy evaluation of an agent
ADDED_COLUMNS = {"plugins": ""}  # columns a ledger written before them lacks, and what they held then


@dataclass
class Ledger:
    agents: pd.DataFrame  # AGENT_COLUMNS, one row per cell
    curves: pd.DataFrame  # CURVE_COLUMNS, at most CURVE_POINTS rows per cell
    evals: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=EVAL_COLUMNS))  # EVAL_COLUMNS

    def study(self, study: str) -> Ledger:
        return Ledger(
            self.agents[self.agents["study"] == study].reset_index(drop=True),
            self.curves[self.curves["study"] == study].reset_index(drop=True),
            self.evals[self.evals["study"] == study].reset_index(drop=True),
        )

    def missing_seeds(
        self, study: str, variant_hash: str, seeds: Iterable[int], peer: str = "dqnrepro", numerics: int = 1
    ) -> list[int]:
        """The seeds of ``seeds`` that have no row yet for this variant of the study (at this revision
        of the code's numbers)."""
        a = self.agents
        mine = (a["study"] == study) & (a["variant_hash"] == variant_hash) & (a["peer"] == peer)
        have = set(a[mine & (a["numerics"] == numerics)]["seed"])
        return [s for s in seeds if s not in have]


def newest_settings(agents: pd.DataFrame) -> pd.DataFrame:
    """Of a variant's rows, those of its newest settings (the hash of its newest row) and numerics: a
    preset changed since keeps its old rows in the ledger, and a page shows what it trains now."""
    if agents.empty:
        return agents
    newest = agents.sort_values("finished_at").iloc[-1]
    return agents[
        (agents["variant_hash"] == newest["variant_hash"]) & (agents["numerics"] == newest["numerics"])
    ]


def read(folder: Path = LEDGER) -> Ledger:
    """The ledger in ``folder`` (empty tables if it has none yet), checked against its schema
    (``check_schema``); no MLflow involved."""
    agents = _read_csv(folder / AGENTS, AGENT_COLUMNS)
    curves = _read_csv(folder / CURVES, CURVE_COLUMNS)
    evals = _read_csv(folder / EVALS, EVAL_COLUMNS)
    check_schema(agents, folder / AGENTS, unique=True)
    check_schema(curves, folder / CURVES, unique=False)
    check_schema(evals, folder / EVALS, unique=False)
    return Ledger(agents, curves, evals)


INTEGER_COLUMNS = ("seed", "numerics", "episode", "episodes", "env_steps", "cpu_cores", "env_step")
NUMBER_COLUMNS = ("final_eval_mean", "final_eval_std", "solved_score", "success_score", "success_rate",
                  "last100_mean", "wall_s", "core_s", "return_mean100", "time_to_solve_env_steps",
                  "time_to_solve_wall_s", "time_to_solve_core_s", "budget_env_steps",
                  "budget_episodes", "eval_mean")  # fmt: skip
MUST_BE_FINITE = ("final_eval_mean",)  # what every page quotes of a row


def check_schema(table: pd.DataFrame, path: Path, unique: bool) -> None:
    """Each column of ``table`` (read from ``path``) of its type, the quoted numbers finite, and, for the
    agents, one row per cell: a crafted or damaged ledger refused naming the file, row and column (rows
    counted as the file's lines, the header being line 1), before any page is made from it."""

    def refuse(index: Any, column: str, why: str) -> NoReturn:
        line = int(table.index.get_loc(index)) + 2
        raise ValueError(f"{path}, line {line}, column {column}: {why}; it is not a ledger dqnrepro wrote")

    for column in (c for c in INTEGER_COLUMNS if c in table.columns):
        values = pd.to_numeric(table[column], errors="coerce")
        bad = table[column].notna() & (values.isna() | (values % 1 != 0))
        if column in ("seed", "numerics", "episode"):
            bad |= table[column].isna()
        if bad.any():
            index = bad.idxmax()
            refuse(index, column, f"{str(table.at[index, column])[:60]!r} is not a whole number")
    for column in (c for c in NUMBER_COLUMNS if c in table.columns):
        values = pd.to_numeric(table[column], errors="coerce")
        bad = table[column].notna() & values.isna()
        if column in MUST_BE_FINITE:
            bad |= ~np.isfinite(values.fillna(np.nan).to_numpy(dtype=float))
        if bad.any():
            index = bad.idxmax()
            refuse(index, column, f"{str(table.at[index, column])[:60]!r} is not a number it may hold")
    if unique and not table.empty:
        repeated = table.duplicated(subset=KEY, keep="first")
        if repeated.any():
            index = repeated.idxmax()
            cell = ", ".join(f"{k}={table.at[index, k]}" for k in KEY)
            refuse(index, "cell", f"a second row for the cell ({cell}): each cell has one row")


def _read_csv(path: Path, columns: list[str]) -> pd.DataFrame:
    if not path.exists():
        return pd.DataFrame(columns=columns)
    try:
        check_user_file(path, "ledger file", LEDGER_MAX_BYTES)  # not a FIFO, a device or a folder
    except ConfigError as err:
        raise ValueError(str(err)) from None
    table = pd.read_csv(path, dtype={"variant_hash": str, "code_commit": str, "run_id": str, "plugins": str})
    for column, before in ADDED_COLUMNS.items():
        if column in columns and column not in table.columns:
            table[column] = before
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ValueError(f"{path} lacks the ledger's columns {missing}: it is not a dqnrepro ledger file")
    return table[columns].map(_unescaped)


def write(ledger: Ledger, folder: Path = LEDGER) -> None:
    """Both files whole, sorted by cell, so that the same results always give the same bytes (under the
    ledger's lock, each through a temp file of its own)."""
    with _locked(folder):
        for table, name, columns in _files(ledger):
            _replace_file(folder / name, [_header(columns), *_lines(table, columns)])


def add(new: Ledger, folder: Path = LEDGER) -> None:
    """``new``'s cells into the ledger, each replacing the rows of the same cell: the one writer of a
    ledger in use. Read, merged and written under the ledger's lock (two exports at once both land), each
    file through a temp file of its own; every other cell's lines stay byte for byte as they were."""
    with _locked(folder):
        for table, name, columns in _files(new):
            path = folder / name
            old = _read_csv_lines(path)
            if old and old[0] != _header(columns):
                old = _with_added_columns(path, old, columns)
            fresh = _lines(table, columns)
            replaced = {_cell(line) for line in fresh}
            kept = [line for line in old[1:] if _cell(line) not in replaced]
            _replace_file(path, [_header(columns), *sorted([*kept, *fresh], key=_order)])


def _read_csv_lines(path: Path) -> list[str]:
    if not path.exists():
        return []
    try:
        check_user_file(path, "ledger file", LEDGER_MAX_BYTES)
    except ConfigError as err:
        raise ValueError(str(err)) from None
    return path.read_text().splitlines()


def _with_added_columns(path: Path, old: list[str], columns: list[str]) -> list[str]:
    """The lines of a ledger written before its last columns (``ADDED_COLUMNS``) existed: each line
    gains the empty fields they held then, and is otherwise left as it was; any other header is
    refused (``_read_csv`` names what is missing)."""
    added = [c for c in columns if c in ADDED_COLUMNS]
    if old[0] == _header([c for c in columns if c not in added]) and columns[-len(added) :] == added:
        return [_header(columns), *(line + "," * len(added) for line in old[1:])]
    _read_csv(path, columns)  # a ledger file whose columns are not the ledger's: named
    raise ValueError(f"{path}: its columns are not in the ledger's order; rewrite it with write()")


def _files(ledger: Ledger) -> list[tuple[pd.DataFrame, str, list[str]]]:
    return [
        (ledger.agents, AGENTS, AGENT_COLUMNS),
        (ledger.curves, CURVES, CURVE_COLUMNS),
        (ledger.evals, EVALS, EVAL_COLUMNS),
    ]


FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r", "'")  # what a spreadsheet would run as a formula


def _escaped(value: object) -> object:
    """A text cell that a spreadsheet would read as a formula (``=HYPERLINK(...)``) kept as text: a
    leading ``'``; numbers are left alone (``-1.5``). ``_unescaped`` undoes it on reading."""
    if isinstance(value, str) and value.startswith(FORMULA_STARTS):
        try:
            float(value)
        except ValueError:
            return "'" + value
    return value


def _unescaped(value: object) -> object:
    if isinstance(value, str) and value.startswith("'") and value[1:].startswith(FORMULA_STARTS):
        return value[1:]
    return value


def _header(columns: list[str]) -> str:
    return ",".join(columns)


def _lines(table: pd.DataFrame, columns: list[str]) -> list[str]:
    """Each row as the CSV line the ledger writes for it (no header), text cells escaped."""
    if table.empty:
        return []
    safe = table.reindex(columns=columns).map(_escaped)
    text = safe.to_csv(index=False, header=False, float_format="%.6g", lineterminator="\n")
    return text.splitlines()


def _fields(line: str) -> list[str]:
    return next(csv.reader([line]))


def _cell(line: str) -> tuple[str, ...]:
    return tuple(_fields(line)[: len(KEY)])


def _order(line: str) -> tuple:
    """The sort of ``write``: by cell (numbers as numbers), then a curve's episode."""
    fields = _fields(line)
    ranked = [fields[i] for i in range(len(KEY))] + ([fields[len(KEY)]] if len(fields) > len(KEY) + 3 else [])
    return tuple((0, float(f), "") if _is_number(f) else (1, 0.0, f) for f in ranked)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return text.strip() != ""


def _replace_file(path: Path, lines: list[str]) -> None:
    """``path`` replaced by ``lines`` through a temp file of this writer's own, renamed over it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write("\n".join(lines) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """The ledger's lock (``.ledger.lock`` in its folder, flock): one writer at a time."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / ".ledger.lock", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def merged(ledger: Ledger, new: Ledger) -> Ledger:
    """``ledger`` with ``new``'s cells added, each replacing the row of the same cell if there was one."""
    cells = set(map(tuple, new.agents[KEY].astype(str).to_numpy()))

    def kept(table: pd.DataFrame) -> pd.DataFrame:
        if table.empty:
            return table
        return table[[tuple(row) not in cells for row in table[KEY].astype(str).to_numpy()]]

    def joined(old: pd.DataFrame, fresh: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
        parts = [t for t in (kept(old), fresh) if not t.empty]
        return (pd.concat(parts, ignore_index=True) if parts else fresh).reindex(columns=columns)

    return Ledger(
        joined(ledger.agents, new.agents, AGENT_COLUMNS),
        joined(ledger.curves, new.curves, CURVE_COLUMNS),
        joined(ledger.evals, new.evals, EVAL_COLUMNS),
    )


def machines(agents: pd.DataFrame) -> str:
    """Where the rows were trained: each CPU model and core count, with its count of agents."""
    found = agents.groupby(["cpu_model", "cpu_cores"]).size()
    return "; ".join(f"{model}, {int(cores)} cores ({n} agents)" for (model, cores), n in found.items())


def thinned_curve(returns: np.ndarray, env_steps: np.ndarray, points: int = CURVE_POINTS) -> pd.DataFrame:
    """An agent's learning curve as the ledger keeps it: the mean of the last ``MOVING_AVERAGE`` episodes'
    returns at up to ``points`` episodes spread evenly from its first to its last."""
    n = len(returns)
    if n == 0:
        return pd.DataFrame(columns=["episode", "env_step", "return_mean100"])
    cumulative = np.concatenate([[0.0], np.cumsum(returns, dtype=np.float64)])
    picks = np.unique(np.linspace(0, n - 1, min(points, n)).round().astype(int))
    start = np.maximum(picks + 1 - MOVING_AVERAGE, 0)
    means = (cumulative[picks + 1] - cumulative[start]) / (picks + 1 - start)
    return pd.DataFrame({"episode": picks, "env_step": env_steps[picks], "return_mean100": means})


def _preset(variant: str) -> str:
    for token in variant.split():
        if token.startswith("+experiment="):
            return token.split("=", 1)[1]
    return ""


def _short(target: str | None) -> str:
    """``dqnrepro.learners.dqn.DQNLearner`` -> ``DQNLearner``."""
    return (target or "").rsplit(".", 1)[-1]


def export(client, study: str, experiment: str | None = None) -> Ledger:
    """The study's finished runs in the store as ledger rows (what ``load_study`` reads, with each
    run's tags and params for where it came from)."""
    from analysis.runs import load_study

    data = load_study(client, study, experiment)
    rows, curves, evals = [], [], []
    for r in data.runs.itertuples():
        run = client.get_run(r.run_id)
        tags, params, metrics = run.data.tags, run.data.params, run.data.metrics
        peer = tags.get("peer", "dqnrepro")
        variant_hash = (
            tags.get("variant_hash") or hashlib.sha256(f"{peer}:{r.variant}".encode()).hexdigest()[:16]
        )
        numerics = int(tags.get("numerics", "1"))
        cell = {"study": study, "variant_hash": variant_hash, "seed": int(r.seed), "peer": peer}
        cell["numerics"] = numerics
        episodes = data.episodes[data.episodes["run_id"] == r.run_id]
        scores = episodes["score"].to_numpy()
        rows.append(
            {
                **cell,
                "task": params.get("env.id", tags.get("env_id", "")),
                "preset": _preset(r.variant),
                "variant": r.variant,
                "learner": _short(params.get("learner._target_")) or tags.get("algo", ""),
                "budget_env_steps": params.get("budget.env_steps", ""),
                "budget_episodes": params.get("budget.episodes", ""),
                "final_eval_mean": r.final_eval,
                "final_eval_std": metrics.get("summary/final_eval_std", np.nan),
                "eval_episodes": params.get("eval.episodes", tags.get("eval_episodes", "")),
                "solved_score": r.solved_score,
                "solved": bool(r.final_eval >= r.solved_score) if not np.isnan(r.solved_score) else "",
                "time_to_solve_env_steps": r.time_to_solve_env_steps,
                "time_to_solve_wall_s": r.time_to_solve_wall_s,
                "time_to_solve_core_s": r.time_to_solve_core_s,
                "episodes": len(episodes),
                "success_score": r.success_score,
                "success_rate": float((scores >= r.success_score).mean()) if len(scores) else np.nan,
                "last100_mean": float(scores[-MOVING_AVERAGE:].mean()) if len(scores) else np.nan,
                "env_steps": r.env_steps,
                "wall_s": r.wall_time_s,
                "core_s": r.core_s,
                "code_commit": tags.get("git_commit", "unknown"),
                "code_dirty": tags["git_dirty"].lower() == "true" if "git_dirty" in tags else "",
                "plugins": tags.get("plugins", ""),
                "cpu_model": tags.get("cpu_model", "unknown"),
                "cpu_cores": tags.get("cpu_cores", ""),
                "run_id": r.run_id,
                "finished_at": pd.Timestamp(run.info.end_time or 0, unit="ms", tz="UTC").strftime(
                    "%Y-%m-%dT%H:%M:%SZ"
                ),
            }
        )
        curve = thinned_curve(scores, episodes["env_step"].to_numpy())
        curves.append(curve.assign(**cell))
        history = client.get_metric_history(r.run_id, "eval/return_mean")  # the final one too, at its end
        points = [(m.step, m.value) for m in sorted(history, key=lambda m: (m.step, m.timestamp))]
        evals.append(pd.DataFrame(points, columns=["env_step", "eval_mean"]).assign(**cell))
    agents = pd.DataFrame(rows, columns=AGENT_COLUMNS)

    def table(parts: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
        parts = [p for p in parts if not p.empty]
        return (pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)).reindex(
            columns=columns
        )

    return Ledger(agents, table(curves, CURVE_COLUMNS), table(evals, EVAL_COLUMNS))


def main(argv: list[str] | None = None) -> int:
    from analysis.runs import ReportError, default_store, open_store

    parser = argparse.ArgumentParser(prog="python -m analysis.ledger", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    exp = sub.add_parser("export", help="add a study's finished runs from an MLflow store to the ledger")
    exp.add_argument("--study", required=True, action="append", help="a study (tag); repeat for several")
    exp.add_argument(
        "--store", default=None, help="MLflow tracking URI (default: MLFLOW_TRACKING_URI or ./mlflow.db)"
    )
    exp.add_argument("--experiment", default=None, help="only runs of this MLflow experiment")
    show = sub.add_parser("show", help="cells per study, variant and peer")
    for p in (exp, show):
        p.add_argument("--ledger", type=Path, default=LEDGER, help=f"default: {LEDGER.relative_to(ROOT)}/")
    args = parser.parse_args(argv)
    try:
        ledger = read(args.ledger)
    except ValueError as err:  # not a ledger's file: named
        print(f"ledger: {err}", file=sys.stderr)
        return 2
    if args.command == "show":
        counts = ledger.agents.groupby(["study", "preset", "variant_hash", "peer"]).size()
        print(counts.rename("agents").reset_index().to_string(index=False) if len(counts) else "empty")
        return 0
    try:
        client = open_store(args.store or default_store())
        exports = [(study, export(client, study, args.experiment)) for study in args.study]
    except ReportError as err:
        print(f"ledger: {err}", file=sys.stderr)
        return 2
    for study, new in exports:
        add(new, args.ledger)
        print(f"ledger: {study}: {len(new.agents)} agent(s) -> {args.ledger / AGENTS}")
    return 0


if __name__ == "__main__":
    from dqnrepro.uris import credentials_to_environment  # a store's password off the command line

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)
    sys.exit(main())
