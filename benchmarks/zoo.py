"""`make zoo`: the classic-control presets on seeds no search used, beside Stable-Baselines3's DQN and
sb3-contrib's QR-DQN with RL Baselines3 Zoo's tuned settings, on the same seeds, budgets and machine;
what the ledger (results/) lacks of it, and nothing else, then docs/zoo.md from the ledger.

    make zoo                                   # every missing cell of every task
    python benchmarks/zoo.py --plan            # what is missing and what training it costs; trains nothing
    python benchmarks/zoo.py --plan --rerun --record   # every row's cost from an empty ledger -> results/
    python benchmarks/zoo.py --tasks acrobot --variants none --peers qrdqn
    python benchmarks/zoo.py --tasks cartpole --variants cartpole --rerun   # train it again

The table (tasks, variants, RL Zoo's settings and published numbers) is ``analysis/zoo.py``. A cell is
(study ``zoo-<task>``, the variant's settings hash, seed, side, numerics): a preset whose settings
change, or a change of the code's numbers, makes its cells missing again. dqnrepro trains a variant's
missing seeds as two processes of half of them each, both cores busy; the peer one seed per process,
two at a time. Runs go to an MLflow store (``--store``, else MLFLOW_TRACKING_URI, else ./mlflow.db) and
from there into the ledger as each variant ends, so a stopped `make zoo` keeps what it finished. Every
row's estimate (``--plan``'s) is printed before anything trains, and each row's wall time beside it.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import re
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "src"))

from analysis import ledger as ledger_module  # noqa: E402
from analysis.zoo import (  # noqa: E402
    ESTIMATE_FILE,
    EVAL_EPISODES,
    NOT_RUN_HERE,
    PEERS,
    SEEDS,
    TASKS,
    Task,
    peer_settings,
    peer_variant,
    peer_variant_hash,
    study_of,
)

ESTIMATE = ROOT / "results" / ESTIMATE_FILE  # `--plan --rerun --record`: every row's estimate


# ---------------------------------------------------------------- the peer (one seed per process)
def _lr(value):
    if isinstance(value, str) and value.startswith("lin_"):  # RL Zoo's linear schedule to 0
        start = float(value[4:])
        return lambda progress_remaining: progress_remaining * start
    return value


def greedy_eval(predict, env_id: str, seed: int) -> list[float]:
    import gymnasium as gym

    env = gym.make(env_id)
    returns = []
    for episode in range(EVAL_EPISODES):
        obs, _ = env.reset(seed=10_000 + seed * 100 + episode) if episode == 0 else env.reset()
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(int(predict(obs)))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return returns


def train_peer(algo: str, task: Task, seed: int, store: str, steps: int | None) -> str:
    """Train SB3's DQN or sb3-contrib's QR-DQN with RL Zoo's settings; log it as the report reads runs."""
    import gymnasium as gym
    import mlflow
    import numpy as np
    import torch
    from mlflow.entities import Metric, Param, RunTag
    from stable_baselines3.common.monitor import Monitor

    from dqnrepro.tracking.provenance import git_state, machine_state

    torch.set_num_threads(1)
    if algo == "dqn":
        from stable_baselines3 import DQN as Algo
    else:
        from sb3_contrib import QRDQN as Algo
    params = peer_settings(algo, task.env_id, steps)
    steps = params.pop("n_timesteps")
    params["learning_rate"] = _lr(params["learning_rate"])
    env = Monitor(gym.make(task.env_id))
    start, cpu = time.perf_counter(), time.process_time()
    model = Algo("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **params)
    model.learn(total_timesteps=steps)
    wall, core = time.perf_counter() - start, time.process_time() - cpu
    evals = greedy_eval(lambda obs: model.predict(obs, deterministic=True)[0], task.env_id, seed)
    client = mlflow.MlflowClient(store)
    name = f"sb3_{algo}"
    experiment = client.get_experiment_by_name(name)
    experiment_id = experiment.experiment_id if experiment else client.create_experiment(name)
    tags = {
        "study": study_of(task),
        "variant": peer_variant(algo),
        "variant_hash": peer_variant_hash(algo, task.env_id, steps if steps else None),
        "seed": str(seed),
        "peer": PEERS[algo][0],
        "mlflow.runName": f"{name}/{task.env_id}/seed{seed}",
        **git_state(),
        **machine_state(),
    }
    run_id = client.create_run(experiment_id, tags=tags).info.run_id
    now = int(time.time() * 1000)
    returns, lengths = env.get_episode_rewards(), env.get_episode_lengths()
    ended = np.cumsum(lengths)
    metrics = [Metric("episode/return", float(r), now, i) for i, r in enumerate(returns)]
    metrics += [Metric("episode/env_step", float(e), now, i) for i, e in enumerate(ended)]
    summary = {
        "final_eval_mean": float(np.mean(evals)),
        "final_eval_std": float(np.std(evals)),
        "wall_time_s": wall,
        "core_s": core,
        "env_steps": float(steps),
        "env_steps_per_s": steps / wall,
    }
    metrics += [Metric(f"summary/{k}", v, now, steps) for k, v in summary.items()]
    params_logged = [
        Param("env.id", task.env_id),
        Param("env.solved_score", str(task.solved)),
        Param("env.success_score", str(task.solved)),
        Param("eval.episodes", str(EVAL_EPISODES)),
    ]
    params_logged += [
        Param(f"rl_zoo.{k}", str(v)[:500]) for k, v in peer_settings(algo, task.env_id, steps).items()
    ]
    for i in range(0, len(metrics), 1000):
        client.log_batch(run_id, metrics=metrics[i : i + 1000], params=params_logged if i == 0 else [])
    client.log_batch(run_id, tags=[RunTag("finished_by", "benchmarks/zoo.py")])
    client.set_terminated(run_id, "FINISHED")
    return run_id


PILOT_SECONDS = 8.0  # of the peer's learning phase, timed after its first half (warm-up left out)


def peer_pilot(algo: str, task: Task, seconds: float = PILOT_SECONDS) -> dict[str, float]:
    """One peer run's cost from a short timed pilot with RL Zoo's settings: env steps before learning
    starts (random actions), then the learning phase (its train_freq and gradient_steps) for ``seconds``,
    its rate read from the second half; one greedy episode for the evaluation. Returns the phases'
    seconds for a whole run (``n_timesteps`` env steps and ``EVAL_EPISODES`` greedy episodes)."""
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    if algo == "dqn":
        from stable_baselines3 import DQN as Algo
    else:
        from sb3_contrib import QRDQN as Algo
    params = peer_settings(algo, task.env_id)
    steps = int(params.pop("n_timesteps"))
    params["learning_rate"] = _lr(params["learning_rate"])
    starts = int(params.get("learning_starts", 100))
    probe = 2_000
    before = 0.0  # per env step before learning starts (RL Zoo's Acrobot learns from the first)
    if starts:
        model = Algo("MlpPolicy", gym.make(task.env_id), seed=0, device="cpu", verbose=0, **params)
        began = time.perf_counter()
        model.learn(total_timesteps=min(starts, probe))
        before = (time.perf_counter() - began) / min(starts, probe)
    params["learning_starts"] = int(params.get("batch_size", 32))  # straight into learning
    model = Algo("MlpPolicy", gym.make(task.env_id), seed=0, device="cpu", verbose=0, **params)
    chunk, done, marks = 256, 0, [(0.0, 0)]
    began = time.perf_counter()
    while time.perf_counter() - began < seconds or len(marks) < 3:  # two chunks at least: one past warm-up
        model.learn(total_timesteps=chunk, reset_num_timesteps=False)
        done += chunk
        marks.append((time.perf_counter() - began, done))
    half = next(m for m in marks[1:] if m[0] >= marks[-1][0] / 2 or m is marks[-2])
    learning = (marks[-1][0] - half[0]) / max(marks[-1][1] - half[1], 1)  # per env step, learning
    env, began, length = gym.make(task.env_id), time.perf_counter(), 0
    obs, _ = env.reset(seed=0)
    finished = False
    while not finished:
        obs, _, terminated, truncated, _ = env.step(int(model.predict(obs, deterministic=True)[0]))
        length, finished = length + 1, terminated or truncated
    episode = time.perf_counter() - began
    return {
        "before learning": min(starts, steps) * before,
        "learning": max(steps - starts, 0) * learning,
        "evaluation": EVAL_EPISODES * episode,  # an episode as long as the pilot's (up to the time limit)
    }


def _peer_job(args: tuple) -> tuple[str, float]:
    algo, task, seed, store, steps = args
    start = time.perf_counter()
    train_peer(algo, task, seed, store, steps)
    return f"{algo} {task.env_id} seed {seed}", time.perf_counter() - start


# ---------------------------------------------------------------- dqnrepro (two processes per variant)
def variant_hash_of(overrides: list[str]) -> str:
    """The settings hash dqnrepro tags these overrides' runs with (``dqnrepro.identity.variant_hash``)."""
    from dqnrepro.identity import settings_of, variant_hash

    return variant_hash(settings_of(overrides))


def contiguous(seeds: list[int]) -> list[list[int]]:
    """``seeds`` as runs of consecutive seeds (a job trains seed, seed + 1, ...)."""
    groups: list[list[int]] = []
    for s in sorted(seeds):
        if groups and s == groups[-1][-1] + 1:
            groups[-1].append(s)
        else:
            groups.append([s])
    return groups


def split_in_two(seeds: list[int]) -> list[list[int]]:
    """Two jobs of consecutive seeds with about half of ``seeds`` each (more where they are not one run)."""
    groups = []
    for run in contiguous(seeds):
        half = (len(run) + 1) // 2
        groups += [run[:half], run[half:]] if len(run) > 1 else [run]
    return [g for g in groups if g]


def train_dqnrepro(
    overrides: list[str], seeds: list[int], study: str, store: str, out: Path, steps: int | None
) -> float:
    """A variant's ``seeds`` as processes of consecutive seeds, two at a time; returns the wall time."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_TRACKING_URI": store}
    start = time.perf_counter()
    groups = split_in_two(seeds)
    for at in range(0, len(groups), 2):
        procs = []
        for group in groups[at : at + 2]:
            folder = Path(tempfile.mkdtemp(prefix="zoo-", dir=out))
            cmd = [sys.executable, "-m", "dqnrepro.train", *overrides]
            cmd += [f"budget.env_steps={steps}"] if steps else []
            cmd += [f"seed={group[0]}", f"num_seeds={len(group)}", f"study={study}"]
            cmd += ["logging.progress=false", f"output_dir={folder}", f"hydra.run.dir={folder}"]
            procs.append(
                subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            )
        logs = [p.communicate()[0] for p in procs]
        if any(p.returncode for p in procs):
            raise RuntimeError(f"{' '.join(overrides)} failed:\n" + "\n".join(log[-3000:] for log in logs))
    return time.perf_counter() - start


def append_to_ledger(
    store: str,
    study: str,
    variant_hash: str,
    seeds: list[int],
    peer: str,
    folder: Path = ledger_module.LEDGER,
) -> int:
    """The cells just trained, from the store into the ledger (only those: the store may hold others)."""
    import mlflow

    client = mlflow.MlflowClient(store)
    new = ledger_module.export(client, study)
    a = new.agents
    keep = (a["variant_hash"] == variant_hash) & (a["peer"] == peer) & a["seed"].isin(seeds)
    cells = set(map(tuple, a.loc[keep, ledger_module.KEY].astype(str).to_numpy()))

    def of_cells(table):
        return table[[tuple(r) in cells for r in table[ledger_module.KEY].astype(str).to_numpy()]]

    # the ledger's one writer, under its lock: the cells' rows, curves and periodic evaluations
    ledger_module.add(ledger_module.Ledger(a[keep], of_cells(new.curves), of_cells(new.evals)), folder)
    return int(keep.sum())


# ---------------------------------------------------------------- what is missing
def missing_cells(
    tasks: list[Task],
    wanted: set[str] | None,
    algos: list[str],
    rerun: bool,
    steps: int | None,
    folder: Path = ledger_module.LEDGER,
) -> list[tuple]:
    """(task, label, overrides or algo, variant hash, missing seeds) of every cell to train."""
    from dqnrepro import NUMERICS_REVISION

    ledger = ledger_module.read(folder)
    todo = []
    for task in tasks:
        study = study_of(task)
        for label, overrides in task.variants:
            if wanted is not None and label not in wanted:
                continue
            full = overrides + ([f"budget.env_steps={steps}"] if steps else [])
            vh = variant_hash_of(full)
            seeds = SEEDS if rerun else ledger.missing_seeds(study, vh, SEEDS, "dqnrepro", NUMERICS_REVISION)
            if seeds:
                todo.append((task, label, full, vh, seeds))
        for algo in algos:
            vh = peer_variant_hash(algo, task.env_id, steps)
            seeds = SEEDS if rerun else ledger.missing_seeds(study, vh, SEEDS, PEERS[algo][0], 1)
            if seeds:
                todo.append((task, PEERS[algo][1], algo, vh, seeds))
    return todo


def runnable_here(todo: list) -> list:
    """The missing cells less the rows too long for this machine (``NOT_RUN_HERE``)."""
    return [cell for cell in todo if (cell[0].name, cell[1]) not in NOT_RUN_HERE]


def plan(todo: list) -> list[dict]:
    """What is missing and what it costs here: dqnrepro's side from ``plan=true``, the peer's from a short
    timed pilot (``peer_pilot``), each laid two at a time as ``make zoo`` runs them. Returns a row per
    cell: its task, row, seeds and estimated minutes of wall time (both cores)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    estimates = []
    for task, label, what, _, seeds in todo:
        print(f"{task.name}: {label}: {len(seeds)} seed(s) missing ({seeds[0]}-{seeds[-1]})", flush=True)
        if not isinstance(what, list):
            phases = peer_pilot(what, task)
            run = sum(phases.values())
            shown = ", ".join(f"{k} {v:.0f}" for k, v in phases.items())
            rounds = -(-len(seeds) // 2)
            print(
                f"  each run about {run / 60:.1f} min (s: {shown}); {rounds} rounds of two: "
                f"{rounds * run / 60:.1f} min"
            )
            seconds = rounds * run
        else:
            group = split_in_two(seeds)[0]
            cmd = [sys.executable, "-m", "dqnrepro.train", *what, f"seed={group[0]}"]
            cmd += [f"num_seeds={len(group)}", "plan=true"]
            done = subprocess.run(cmd, env=env, capture_output=True, text=True)
            lines = [line for line in done.stdout.splitlines() if "one job:" in line]
            print(f"  each of its jobs (2 at a time): {lines[0].strip() if lines else done.stderr[-300:]}")
            seconds = plan_seconds(lines[0]) if lines else float("nan")
        estimates.append({"task": task.name, "row": label, "seeds": len(seeds), "estimate_min": seconds / 60})
    total = sum(e["estimate_min"] for e in estimates)
    print(f"zoo: about {total / 60:.1f} h of both cores for these {len(estimates)} row(s)", flush=True)
    return estimates


def plan_seconds(line: str) -> float:
    """The point estimate of plan=true's "one job: about 4.8 min (...)" line, in seconds."""
    found = re.search(r"about ([0-9.]+) (s|min|h)\b", line)
    if not found:
        return float("nan")
    return float(found.group(1)) * {"s": 1, "min": 60, "h": 3600}[found.group(2)]


def record(estimates: list[dict], path: Path = ESTIMATE) -> None:
    """The estimate of the whole zoo from an empty ledger, with its machine and date, for docs/zoo.md."""
    import pandas as pd

    from dqnrepro.tracking.provenance import machine_state

    machine = machine_state()
    table = pd.DataFrame(estimates).assign(
        cpu_model=machine["cpu_model"], cpu_cores=machine["cpu_cores"], date=time.strftime("%Y-%m-%d")
    )
    table.to_csv(path, index=False, float_format="%.2f", lineterminator="\n")
    print(f"zoo: the estimate of every row from an empty ledger -> {path.relative_to(ROOT)}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--store", default=os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{ROOT / 'mlflow.db'}"
    )
    parser.add_argument("--tasks", default=",".join(t.name for t in TASKS))
    parser.add_argument(
        "--variants", help="dqnrepro's variants (their labels, comma-separated), or none; default all"
    )
    parser.add_argument("--peers", default="dqn,qrdqn", help="the peer's algorithms (dqn, qrdqn), or none")
    parser.add_argument(
        "--rerun", action="store_true", help="train the chosen cells even where the ledger has them"
    )
    parser.add_argument("--plan", action="store_true", help="say what is missing and its cost; train nothing")
    parser.add_argument(
        "--long", action="store_true", help="also the rows of analysis/zoo.py's NOT_RUN_HERE (hours here)"
    )
    parser.add_argument(
        "--record",
        action="store_true",
        help=f"with --plan --rerun over every task and side: write the estimate to {ESTIMATE.name}",
    )
    parser.add_argument(
        "--steps", type=int, help="env steps per run instead of each budget: checks the script"
    )
    args = parser.parse_args()
    known = {t.name: t for t in TASKS}
    unknown = [n for n in args.tasks.split(",") if n not in known]
    if unknown:
        parser.error(f"--tasks: unknown {unknown}; choose from {sorted(known)}")
    tasks = [known[n] for n in args.tasks.split(",")]
    algos = [] if args.peers == "none" else args.peers.split(",")
    if not set(algos) <= set(PEERS):
        parser.error(
            f"--peers: unknown {sorted(set(algos) - set(PEERS))}; choose from {sorted(PEERS)} or none"
        )
    lacking = [m for m in ("stable_baselines3", "sb3_contrib") if importlib.util.find_spec(m) is None]
    if algos and lacking:
        parser.error(
            f"--peers {','.join(algos)}: {', '.join(lacking)} not installed; `make zoo` installs them "
            "(the bench extra: pip install -e '.[bench]'), or give --peers none"
        )
    labels = {label for t in tasks for label, _ in t.variants}
    wanted = (
        None if not args.variants else set() if args.variants == "none" else set(args.variants.split(","))
    )
    if wanted and wanted - labels:
        parser.error(f"--variants: unknown {sorted(wanted - labels)}; the chosen tasks have {sorted(labels)}")
    if args.record and not (args.plan and args.rerun and len(tasks) == len(TASKS) and wanted is None):
        parser.error("--record: the whole zoo's estimate needs --plan --rerun, every task and variant")
    if args.record and set(algos) != set(PEERS):
        parser.error(f"--record: the whole zoo's estimate needs every peer (--peers {','.join(PEERS)})")
    todo = missing_cells(tasks, wanted, algos, args.rerun, args.steps)
    if not args.long:
        for task, label, *_ in [c for c in todo if c not in runnable_here(todo)]:
            estimate, command = NOT_RUN_HERE[(task.name, label)]
            print(f"zoo: {task.name}: {label}: not run here ({estimate}); on a cluster: {command}")
        todo = runnable_here(todo)
    if args.plan or not todo:
        print("zoo: nothing is missing from the ledger" if not todo else "zoo: --plan, nothing trained")
        estimates = plan(todo) if args.plan else []
        if args.record:
            record(estimates)
        return
    # every row's estimate before anything trains (--steps, a check of the script, has none)
    estimates = [] if args.steps else plan(todo)
    work = Path(tempfile.mkdtemp(prefix="zoo-outputs-"))
    began = time.perf_counter()
    for i, (task, label, what, vh, seeds) in enumerate(todo):
        study = study_of(task)
        if isinstance(what, list):
            wall = train_dqnrepro(what, seeds, study, args.store, work, args.steps)
            rows = append_to_ledger(args.store, study, vh, seeds, "dqnrepro")
        else:
            jobs = [(what, task, s, args.store, args.steps) for s in seeds]
            start = time.perf_counter()
            with ProcessPoolExecutor(max_workers=2) as pool:
                for done, seconds in pool.map(_peer_job, jobs):
                    print(f"  peer {done}: {seconds:.0f} s", flush=True)
            wall = time.perf_counter() - start
            rows = append_to_ledger(args.store, study, vh, seeds, PEERS[what][0])
        against = f" (estimate {estimates[i]['estimate_min']:.1f} min)" if estimates else ""
        print(
            f"zoo: {task.name}: {label}: {len(seeds)} seed(s) in {wall:.0f} s{against} -> "
            f"{rows} ledger row(s)",
            flush=True,
        )
    total = f" (estimate {sum(e['estimate_min'] for e in estimates):.1f} min)" if estimates else ""
    print(f"zoo: {(time.perf_counter() - began) / 60:.1f} min of training{total}", flush=True)
    subprocess.run([sys.executable, "-m", "analysis.pages"], cwd=ROOT, check=True)


if __name__ == "__main__":
    main()
