"""`make minatar`: the five MinAtar games with the ``minatar_pqn`` preset, what the ledger (results/)
lacks of them and nothing else, one seed per job, two jobs at once; each finished seed goes into the
ledger and docs/minatar.md at once (``--commit``: and into a commit of its own), so a stopped run keeps
every seed it finished.

    python benchmarks/minatar_ledger.py --plan                 # what is missing, each game's plan=true price
    python benchmarks/minatar_ledger.py [--games breakout,asterix] [--jobs 2] [--commit]

The table (games, seeds, the preset, the published references) is ``analysis/minatar.py``. A cell is
(study ``minatar-pqn``, the game's settings hash, seed, numerics): a preset whose settings change makes
its cells missing again. Before a game's first launch its one-seed job is priced with ``plan=true``
(kept in results/minatar_estimate.csv, which the page sets beside each game's measured wall time).
Runs go to an MLflow store (``--store``, else MLFLOW_TRACKING_URI, else ./mlflow.db).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from zoo import ROOT, append_to_ledger, plan_seconds, variant_hash_of  # noqa: E402

from analysis import ledger as ledger_module  # noqa: E402
from analysis import minatar  # noqa: E402

ESTIMATE = ledger_module.LEDGER / minatar.ESTIMATE_FILE
COMMITTED = ["results", "docs/minatar.md", "docs/minatar_curves.csv", "docs/minatar_curves.png"]


def missing(
    games: list[minatar.Game], folder: Path = ledger_module.LEDGER
) -> list[tuple[minatar.Game, str, int]]:
    """(game, settings hash, seed) of every cell the ledger in ``folder`` lacks."""
    from dqnrepro import NUMERICS_REVISION

    ledger = ledger_module.read(folder)
    cells = []
    for game in games:
        vh = variant_hash_of(game.overrides)
        for seed in ledger.missing_seeds(minatar.STUDY, vh, minatar.SEEDS, "dqnrepro", NUMERICS_REVISION):
            cells.append((game, vh, seed))
    return cells


def _env(store: str) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_TRACKING_URI": store}


def price(game: minatar.Game, store: str) -> float:
    """plan=true's point estimate of one seed's job, in minutes, recorded with its machine and date."""
    import pandas as pd

    from dqnrepro.tracking.provenance import machine_state

    cmd = [sys.executable, "-m", "dqnrepro.train", *game.overrides, "num_seeds=1", "plan=true"]
    done = subprocess.run(cmd, env=_env(store), capture_output=True, text=True, cwd=ROOT)
    line = next((x for x in done.stdout.splitlines() if "one job:" in x), "")
    if done.returncode != 0 or not line:
        raise RuntimeError(f"plan=true of {game.name} failed:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    print(f"minatar: {game.title}, one seed: {line.strip()}", flush=True)
    minutes = plan_seconds(line) / 60
    machine = machine_state()
    old = minatar.read_estimate(ESTIMATE.parent)
    row = {"game": game.name, "estimate_min": round(minutes, 1), "cpu_model": machine["cpu_model"]}
    row |= {"cpu_cores": machine["cpu_cores"], "date": time.strftime("%Y-%m-%d")}
    table = pd.concat([old[old["game"] != game.name], pd.DataFrame([row])], ignore_index=True)
    table.to_csv(ESTIMATE, index=False, lineterminator="\n")
    return minutes


def launch(game: minatar.Game, seed: int, store: str, folder: Path) -> subprocess.Popen:
    """The job in ``folder``/job (a folder of its own: a job never writes into one that holds files),
    its console in ``folder``/train.out."""
    cmd = [sys.executable, "-m", "dqnrepro.train", *game.overrides, f"seed={seed}", "num_seeds=1"]
    cmd += [f"study={minatar.STUDY}", "logging.progress=false", f"output_dir={folder / 'job'}"]
    cmd += [f"hydra.run.dir={folder / 'job'}"]
    log = (folder / "train.out").open("w")
    print(f"minatar: {game.title} seed {seed} starts ({folder})", flush=True)
    return subprocess.Popen(cmd, env=_env(store), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)


def finished(
    game: minatar.Game, vh: str, seed: int, folder: Path, code: int, store: str, commit: bool
) -> None:
    """A job's end: its cell into the ledger and the page, then (``commit``) a commit of them."""
    if code != 0:
        print(f"minatar: {game.title} seed {seed} FAILED (exit {code}): {folder / 'train.out'}", flush=True)
        return
    added = append_to_ledger(store, minatar.STUDY, vh, [seed], "dqnrepro")
    subprocess.run([sys.executable, "-m", "analysis.pages"], cwd=ROOT, check=True, env=_env(store))
    print(f"minatar: {game.title} seed {seed} done: {added} row(s) -> results/", flush=True)
    if commit:  # a failed commit (another git command holding the index) leaves the cell in results/
        paths = [p for p in COMMITTED if (ROOT / p).exists()]
        message = f"results: minatar_pqn on {game.title}, seed {seed} (10M env steps), and docs/minatar.md"
        for command in (["add", *paths], ["commit", "-q", "-m", message, "--", *paths]):
            if subprocess.run(["git", "-C", str(ROOT), *command]).returncode != 0:
                print(
                    f"minatar: git {command[0]} failed: the cell is in results/, commit it by hand",
                    flush=True,
                )
                break


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--games", default="", help="comma-separated names (default: all five)")
    parser.add_argument("--jobs", type=int, default=2, help="jobs at once (one seed each)")
    parser.add_argument(
        "--plan", action="store_true", help="say what is missing and its price; train nothing"
    )
    parser.add_argument("--commit", action="store_true", help="commit each finished seed's cell and page")
    parser.add_argument("--limit", type=int, default=None, help="train at most this many missing seeds")
    parser.add_argument(
        "--store", default=os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{ROOT}/mlflow.db"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "minatar")
    args = parser.parse_args()
    wanted = set(filter(None, args.games.split(",")))
    games = [g for g in minatar.GAMES if not wanted or g.name in wanted]
    todo = missing(games)[: args.limit]
    priced = {game.name: price(game, args.store) for game in dict.fromkeys(g for g, _, _ in todo)}
    total = sum(priced[g.name] for g, _, _ in todo)
    print(f"minatar: {len(todo)} seed(s) missing, about {total / 60:.1f} h of one core each", flush=True)
    if args.plan or not todo:
        return
    args.out.mkdir(parents=True, exist_ok=True)
    running: list[tuple[minatar.Game, str, int, Path, subprocess.Popen]] = []
    while todo or running:
        while todo and len(running) < args.jobs:
            game, vh, seed = todo.pop(0)
            folder = Path(tempfile.mkdtemp(prefix=f"minatar-{game.name}-{seed}-", dir=args.out))
            running.append((game, vh, seed, folder, launch(game, seed, args.store, folder)))
        time.sleep(5)
        for game, vh, seed, folder, proc in [j for j in running if j[4].poll() is not None]:
            running.remove((game, vh, seed, folder, proc))
            finished(game, vh, seed, folder, proc.returncode, args.store, args.commit)


if __name__ == "__main__":
    main()
