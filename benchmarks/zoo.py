"""`make zoo`: the classic-control presets on seeds no search used, beside Stable-Baselines3's DQN and
sb3-contrib's QR-DQN with RL Baselines3 Zoo's tuned hyperparameters, on the same seeds, budgets and
machine; then docs/zoo.md.

    make zoo                               # 10 seeds (1000-1009) per task; or:
    python benchmarks/zoo.py --quick       # 3 seeds, a look in a fraction of the time
    python benchmarks/zoo.py --tasks acrobot,mountaincar --rerun-peer

Each task is one study in the MLflow store (``zoo-<task>``, or ``zoo-quick-<task>``), so
``make report STUDY=zoo-acrobot`` draws it in full. dqnrepro trains each variant as two processes of
five seeds, both cores busy; the peer's runs, one seed per process, two at a time, go to the same store
with the metric keys and tags the report reads (``episode/return``, ``episode/env_step``,
``summary/final_eval_mean``, ...) plus ``peer=sb3``. A peer run already in the store for the same
task, algorithm, settings and seed is reused (``--rerun-peer`` trains it again): the peer is slow and
its numbers do not change with dqnrepro's code. Greedy evaluation is the same on both sides: 10
episodes on an env of its own, actions by argmax.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
ROOT = Path(__file__).resolve().parents[1]
SEEDS = list(range(1000, 1010))  # disjoint from every search's and check's seeds (presets' headers)
EVAL_EPISODES = 10

# RL Baselines3 Zoo's tuned settings (rl-baselines3-zoo hyperparams/dqn.yml and qrdqn.yml, the
# versions behind its benchmark.md), by Gymnasium id; LunarLander's are for v2.
RL_ZOO = {
    "dqn": {
        "CartPole-v1": dict(
            n_timesteps=50_000,
            learning_rate=2.3e-3,
            batch_size=64,
            buffer_size=100_000,
            learning_starts=1000,
            gamma=0.99,
            target_update_interval=10,
            train_freq=256,
            gradient_steps=128,
            exploration_fraction=0.16,
            exploration_final_eps=0.04,
            policy_kwargs=dict(net_arch=[256, 256]),
        ),
        "Acrobot-v1": dict(
            n_timesteps=100_000,
            learning_rate=6.3e-4,
            batch_size=128,
            buffer_size=50_000,
            learning_starts=0,
            gamma=0.99,
            target_update_interval=250,
            train_freq=4,
            gradient_steps=-1,
            exploration_fraction=0.12,
            exploration_final_eps=0.1,
            policy_kwargs=dict(net_arch=[256, 256]),
        ),
        "MountainCar-v0": dict(
            n_timesteps=120_000,
            learning_rate=4e-3,
            batch_size=128,
            buffer_size=10_000,
            learning_starts=1000,
            gamma=0.98,
            target_update_interval=600,
            train_freq=16,
            gradient_steps=8,
            exploration_fraction=0.2,
            exploration_final_eps=0.07,
            policy_kwargs=dict(net_arch=[256, 256]),
        ),
        "LunarLander-v3": dict(
            n_timesteps=100_000,
            learning_rate=6.3e-4,
            batch_size=128,
            buffer_size=50_000,
            learning_starts=0,
            gamma=0.99,
            target_update_interval=250,
            train_freq=4,
            gradient_steps=-1,
            exploration_fraction=0.12,
            exploration_final_eps=0.1,
            policy_kwargs=dict(net_arch=[256, 256]),
        ),
    },
    "qrdqn": {
        "CartPole-v1": dict(
            n_timesteps=50_000,
            learning_rate=2.3e-3,
            batch_size=64,
            buffer_size=100_000,
            learning_starts=1000,
            gamma=0.99,
            target_update_interval=10,
            train_freq=256,
            gradient_steps=128,
            exploration_fraction=0.16,
            exploration_final_eps=0.04,
            policy_kwargs=dict(net_arch=[256, 256], n_quantiles=10),
        ),
        "Acrobot-v1": dict(
            n_timesteps=100_000,
            learning_rate=6.3e-4,
            batch_size=128,
            buffer_size=50_000,
            learning_starts=0,
            gamma=0.99,
            target_update_interval=250,
            train_freq=4,
            gradient_steps=-1,
            exploration_fraction=0.12,
            exploration_final_eps=0.1,
            policy_kwargs=dict(net_arch=[256, 256], n_quantiles=25),
        ),
        "MountainCar-v0": dict(
            n_timesteps=120_000,
            learning_rate=4e-3,
            batch_size=128,
            buffer_size=10_000,
            learning_starts=1000,
            gamma=0.98,
            target_update_interval=600,
            train_freq=16,
            gradient_steps=8,
            exploration_fraction=0.2,
            exploration_final_eps=0.07,
            policy_kwargs=dict(net_arch=[256, 256], n_quantiles=25),
        ),
        # RL Zoo's QR-DQN LunarLander uses a linear lr schedule ("lin_1.5e-3"): decays to 0
        "LunarLander-v3": dict(
            n_timesteps=100_000,
            learning_rate="lin_1.5e-3",
            batch_size=128,
            buffer_size=100_000,
            learning_starts=10_000,
            gamma=0.995,
            target_update_interval=1,
            train_freq=256,
            gradient_steps=-1,
            exploration_fraction=0.24,
            exploration_final_eps=0.18,
            policy_kwargs=dict(net_arch=[256, 256], n_quantiles=170),
        ),
    },
}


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
            ("lunarlander_200k", ["+experiment=lunarlander_200k"]),
            ("lunarlander qr", ["+experiment=lunarlander", "learner=qr", "learner.num_quantiles=170"]),
        ],
    ),
]


# ---------------------------------------------------------------- the peer (one seed per process)
def _lr(value):
    if isinstance(value, str) and value.startswith("lin_"):  # RL Zoo's linear schedule to 0
        start = float(value[4:])
        return lambda progress_remaining: progress_remaining * start
    return value


def peer_settings(algo: str, env_id: str, steps: int | None) -> dict:
    """RL Zoo's settings; ``steps`` env steps instead of its budget when given (to check the script)."""
    # a deep copy: the algorithms add entries to the policy_kwargs they are given
    return copy.deepcopy({**RL_ZOO[algo][env_id], **({"n_timesteps": steps} if steps else {})})


def peer_key(algo: str, env_id: str, seed: int, steps: int | None) -> str:
    settings = json.dumps(peer_settings(algo, env_id, steps), sort_keys=True)
    return f"{algo}:{env_id}:{seed}:{hashlib.sha256(settings.encode()).hexdigest()[:12]}"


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


def train_peer(algo: str, task: Task, seed: int, study: str, store: str, steps: int | None) -> str:
    """Train SB3's DQN or sb3-contrib's QR-DQN with RL Zoo's settings; log it as the report reads runs."""
    import gymnasium as gym
    import mlflow
    import numpy as np
    import torch
    from mlflow.entities import Metric, Param, RunTag
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(1)
    if algo == "dqn":
        from stable_baselines3 import DQN as Algo
    else:
        from sb3_contrib import QRDQN as Algo
    params = peer_settings(algo, task.env_id, steps)
    steps = params.pop("n_timesteps")
    params["learning_rate"] = _lr(params["learning_rate"])
    env = Monitor(gym.make(task.env_id))
    start = time.perf_counter()
    model = Algo("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **params)
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - start
    evals = greedy_eval(lambda obs: model.predict(obs, deterministic=True)[0], task.env_id, seed)
    client = mlflow.MlflowClient(store)
    name = f"sb3_{algo}"
    experiment = client.get_experiment_by_name(name)
    experiment_id = experiment.experiment_id if experiment else client.create_experiment(name)
    tags = {
        "study": study,
        "variant": task.env_id,
        "seed": str(seed),
        "peer": "sb3",
        "peer_key": peer_key(algo, task.env_id, seed, steps),
        "mlflow.runName": f"{name}/{task.env_id}/seed{seed}",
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
        "env_steps": float(steps),
        "env_steps_per_s": steps / wall,
    }
    metrics += [Metric(f"summary/{k}", v, now, steps) for k, v in summary.items()]
    params_logged = [
        Param("env.id", task.env_id),
        Param("env.solved_score", str(task.solved)),
        Param("env.success_score", str(task.solved)),
    ]
    params_logged += [
        Param(f"rl_zoo.{k}", str(v)[:500]) for k, v in peer_settings(algo, task.env_id, steps).items()
    ]
    for i in range(0, len(metrics), 1000):
        client.log_batch(run_id, metrics=metrics[i : i + 1000], params=params_logged if i == 0 else [])
    client.log_batch(run_id, tags=[RunTag(k, v) for k, v in tags.items() if k == "peer"])
    client.set_terminated(run_id, "FINISHED")
    return run_id


def _peer_job(args: tuple) -> tuple[str, float]:
    algo, task, seed, study, store, steps = args
    start = time.perf_counter()
    train_peer(algo, task, seed, study, store, steps)
    return f"{algo} {task.env_id} seed {seed}", time.perf_counter() - start


def finished_runs(store: str, study: str, where: str) -> list:
    """The study's FINISHED runs that also match ``where`` (an MLflow filter), in every experiment."""
    import mlflow

    client = mlflow.MlflowClient(store)
    experiments = [e.experiment_id for e in client.search_experiments()]
    return client.search_runs(
        experiments,
        f"tags.study = '{study}' and {where} and attributes.status = 'FINISHED'",
        max_results=50_000,
    )


def cached_peer_runs(store: str, study: str) -> set[str]:
    return {r.data.tags.get("peer_key", "") for r in finished_runs(store, study, "tags.peer = 'sb3'")}


# ---------------------------------------------------------------- dqnrepro (two processes per variant)
def train_dqnrepro(
    overrides: list[str], seeds: list[int], study: str, store: str, out: Path, steps: int | None
) -> float:
    """One variant on ``seeds`` as two processes of half the seeds each, at once; returns the wall time."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MLFLOW_TRACKING_URI": store}
    half = (len(seeds) + 1) // 2
    groups = [seeds[:half], seeds[half:]] if len(seeds) > 1 else [seeds]
    start = time.perf_counter()
    procs = []
    for group in groups:
        folder = Path(tempfile.mkdtemp(prefix="zoo-", dir=out))
        cmd = [
            sys.executable,
            "-m",
            "dqnrepro.train",
            *overrides,
            *([f"budget.env_steps={steps}"] if steps else []),
            f"seed={group[0]}",
            f"num_seeds={len(group)}",
            f"study={study}",
            "logging.progress=false",
            f"output_dir={folder}",
            f"hydra.run.dir={folder}",
        ]
        procs.append(
            subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        )
    logs = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError(f"{' '.join(overrides)} failed:\n" + "\n".join(log[-3000:] for log in logs))
    return time.perf_counter() - start


def trained_seeds(store: str, study: str, variant: str) -> set[int]:
    """Seeds of ``variant`` already FINISHED in ``study``: a rerun of `make zoo` reuses them."""
    runs = finished_runs(store, study, f"tags.variant = '{variant}'")
    return {int(r.data.tags["seed"]) for r in runs if r.data.tags.get("seed", "").isdigit()}


def variant_tag(overrides: list[str]) -> str:
    """The ``variant`` tag dqnrepro.train gives these overrides' runs (job.variant_of)."""
    sys.path.insert(0, str(ROOT / "src"))
    from dqnrepro.job import variant_of

    return variant_of(overrides)


# ---------------------------------------------------------------- docs/zoo.md
def write_page(
    tasks: list[Task], prefix: str, store: str, seeds: list[int], steps: int | None, out: Path
) -> Path:
    """docs/zoo.md from the store alone, so variants trained by earlier invocations count too."""
    sys.path.insert(0, str(ROOT))
    import matplotlib.pyplot as plt
    import mlflow

    from analysis import figures
    from analysis.report import analyse, time_to_solve_columns
    from analysis.runs import load_study
    from analysis.statistics import bootstrap_ci, iqm, wilson_interval

    client = mlflow.MlflowClient(store)
    sections: list[str] = []
    own_total = peer_total = 0.0
    for task in tasks:
        study = f"{prefix}{task.name}"
        s = analyse(load_study(client, study))
        sections += [
            f"## {task.env_id}",
            "",
            f"`make report STUDY={study}` draws every figure of the study.",
            "",
        ]
        rows = []
        for label in s.labels:
            d = s.per_run[s.per_run["label"] == label]
            final = d["final_eval"].dropna().to_numpy()
            k = int((final >= task.solved).sum())
            low, high = wilson_interval(k, len(final))
            ci = bootstrap_ci((final,), iqm)
            algo = "qrdqn" if ("qr" in label.split() or "learner=qr" in label or "qrdqn" in label) else "dqn"
            peer = label.startswith("sb3_")
            iqm_value = float(iqm(final))
            # the peer: the sum of its one-core runs; dqnrepro: its two processes ran at once, so the
            # slower one's training time
            wall = float(d["wall_time_s"].sum() if peer else d["wall_time_s"].max())
            if peer:
                peer_total += wall
            else:
                own_total += wall
            rows.append(
                {
                    "variant": label,
                    "budget (env steps)": f"{d['env_steps'].median():,.0f}",
                    "solved [95% Wilson]": f"{k}/{len(final)} [{100 * low:.0f}, {100 * high:.0f}]%",
                    "final eval IQM [95% CI]": f"{iqm_value:.1f} [{float(ci[0]):.1f}, {float(ci[1]):.1f}]",
                    "mean": f"{final.mean():.1f}",
                    "RL Zoo published": task.published[algo],
                    "IQM - RL Zoo": f"{iqm_value - task.published_mean[algo]:+.1f}",
                    "wall (s)": f"{wall:.0f}" + (" (sum of runs, 1 core each)" if peer else " (2 at once)"),
                    # what a seed costs on one core: comparable when the two sides ran different counts
                    "core-s per seed": f"{(wall if peer else 2 * wall) / max(len(d), 1):.0f}",
                    # the agents' own first periodic eval at the threshold (runs that log it)
                    "time to solve, core s: median [IQR]": time_to_solve_columns(d)[
                        "time to solve, core s: median [IQR]"
                    ],
                }
            )
        sections += [_md(rows), ""]
        missing = not_in_store(task, prefix, store, seeds, steps)
        if missing:
            sections += [
                "Not in the store yet (`make zoo ARGS=--tasks="
                + task.name
                + "` trains them): "
                + ", ".join(missing)
                + ".",
                "",
            ]
        fig = figures.performance_profiles(
            s.profiles, figures.palette(s.labels), f"final eval ({task.env_id})"
        )
        name = f"{prefix}{task.name}_profile.png"
        fig.savefig(out.parent / name, dpi=100)
        plt.close(fig)
        sections += [f"![Performance profile on {task.env_id}]({name})", ""]
    header = [
        "# The classic-control zoo: dqnrepro beside Stable-Baselines3 with RL Zoo's settings",
        "",
        f"Written by `make zoo` ({'quick mode, ' if 'quick' in prefix else ''}{len(seeds)} seeds, "
        f"{seeds[0]}-{seeds[-1]}, disjoint from every search's seeds) on {cpu_name()}, 2 cores. "
        "Both sides train the same seeds and budgets on this machine and evaluate the greedy policy for "
        f"{EVAL_EPISODES} episodes at the end. Solved: final eval >= Gymnasium's reward_threshold, with a "
        "95% Wilson interval. RL Zoo's published numbers (benchmark.md of rl-baselines3-zoo) are one "
        "run each, mean +- std of its evaluation episodes; LunarLander's are for v2, here v3.",
        "",
        f"Training time of the variants below: dqnrepro {own_total / 60:.1f} min on 2 cores (each variant "
        "two processes of half the seeds, at once); the peer "
        f"{peer_total / 60:.1f} core-minutes (one run per core, two at a time: about "
        f"{peer_total / 120:.1f} min on 2 cores). Start-up and evaluation are not in these times.",
        "",
    ]
    footer = [
        "Wall times: dqnrepro's, the training time of the slower of the variant's two processes (both "
        "cores); the peer's, the sum of its runs' training times, each on one core (so half of it is "
        "the elapsed time on two cores). Columns from the MLflow store through `analysis/` (the "
        "report's code); `IQM - RL Zoo` is the gap to RL Zoo's published mean, negative where below it; "
        "`core-s per seed` is the wall time times the cores it held, over the seeds it trained. "
        "`time to solve, core s` is, over the solved seeds, each agent's share of its job's CPU seconds "
        "until its first periodic greedy evaluation at the threshold (evaluation included; its whole run "
        "where no periodic evaluation reached it): n/a for runs trained before dqnrepro logged it "
        "(`summary/time_to_solve_core_s`), filled in as the zoo is retrained.",
        "",
    ]
    out.write_text("\n".join(header + sections + footer) + "\n")
    return out


def not_in_store(task: Task, prefix: str, store: str, seeds: list[int], steps: int | None) -> list[str]:
    """The task's variants (dqnrepro's and the peer's) lacking some of ``seeds`` in the store, and how
    many of them each has."""
    study = f"{prefix}{task.name}"
    budget = [f"budget.env_steps={steps}"] if steps else []
    have = {
        label: len(set(seeds) & trained_seeds(store, study, variant_tag(overrides + budget)))
        for label, overrides in task.variants
    }
    cached = cached_peer_runs(store, study)
    for algo in RL_ZOO:
        have[f"sb3_{algo}"] = sum(peer_key(algo, task.env_id, s, steps) in cached for s in seeds)
    return [f"{label} ({n} of {len(seeds)} seeds)" for label, n in have.items() if n < len(seeds)]


def _md(rows: list[dict]) -> str:
    head = list(rows[0])
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(r[h]) for h in head) + " |" for r in rows]
    return "\n".join(out)


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "this machine"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--store", default=os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{ROOT / 'mlflow.db'}"
    )
    parser.add_argument("--quick", action="store_true", help="3 seeds: a look, not the table")
    parser.add_argument("--tasks", default=",".join(t.name for t in TASKS))
    parser.add_argument(
        "--variants", help="dqnrepro's variants to train (their labels, comma-separated); default all"
    )
    parser.add_argument(
        "--retrain",
        action="store_true",
        help="train dqnrepro's variants even where the store has them (after a preset changed; the "
        "report counts the newest run of each seed)",
    )
    parser.add_argument("--rerun-peer", action="store_true", help="train the peer's runs again")
    parser.add_argument("--skip-peer", action="store_true", help="dqnrepro's side only")
    parser.add_argument(
        "--page-only", action="store_true", help="train nothing: write the page from what the store holds"
    )
    parser.add_argument(
        "--peer-seeds",
        type=int,
        help="train the peer on the first N seeds only (the rest later: runs in the store are reused)",
    )
    parser.add_argument(
        "--peer-algos", default="dqn,qrdqn", help="the peer's algorithms (dqn, qrdqn), comma-separated"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "zoo.md")
    parser.add_argument(
        "--steps", type=int, help="env steps per run instead of each budget: checks the script"
    )
    args = parser.parse_args()
    known = {t.name: t for t in TASKS}
    unknown = [n for n in args.tasks.split(",") if n not in known]
    if unknown:
        parser.error(f"--tasks: unknown {unknown}; choose from {sorted(known)}")
    tasks = [known[n] for n in args.tasks.split(",")]
    algos = args.peer_algos.split(",")
    if not set(algos) <= set(RL_ZOO):
        parser.error(
            f"--peer-algos: unknown {sorted(set(algos) - set(RL_ZOO))}; choose from {sorted(RL_ZOO)}"
        )
    if args.peer_seeds is not None and not 1 <= args.peer_seeds <= len(SEEDS):
        parser.error(f"--peer-seeds: {args.peer_seeds}; give 1 to {len(SEEDS)}")
    labels = {label for t in tasks for label, _ in t.variants}
    strange = sorted(set(args.variants.split(",")) - labels) if args.variants else []
    if strange:
        parser.error(f"--variants: unknown {strange}; the chosen tasks have {sorted(labels)}")
    seeds = SEEDS[:3] if args.quick else SEEDS
    prefix = "zoo-quick-" if args.quick else "zoo-"
    out = (
        args.out if not args.quick or args.out != ROOT / "docs" / "zoo.md" else ROOT / "docs" / "zoo_quick.md"
    )
    out.parent.mkdir(parents=True, exist_ok=True)  # before any training: a bad --out fails at once
    work = Path(tempfile.mkdtemp(prefix="zoo-outputs-"))
    wanted = set(args.variants.split(",")) if args.variants else None

    start = time.perf_counter()
    for task in tasks:
        for label, overrides in task.variants:
            if args.page_only or (wanted is not None and label not in wanted):
                continue
            budget = [f"budget.env_steps={args.steps}"] if args.steps else []
            study = f"{prefix}{task.name}"
            if not args.retrain and set(seeds) <= trained_seeds(
                args.store, study, variant_tag(overrides + budget)
            ):
                print(f"dqnrepro {label}: in the store already, reused", flush=True)
                continue
            wall = train_dqnrepro(overrides, seeds, study, args.store, work, args.steps)
            print(f"dqnrepro {label}: {len(seeds)} seeds in {wall:.0f} s", flush=True)
    print(f"dqnrepro's side: {(time.perf_counter() - start) / 60:.1f} min", flush=True)

    start = time.perf_counter()
    if not (args.skip_peer or args.page_only):
        jobs = []
        for task in tasks:
            done = set() if args.rerun_peer else cached_peer_runs(args.store, f"{prefix}{task.name}")
            for algo in algos:
                jobs += [
                    (algo, task, s, f"{prefix}{task.name}", args.store, args.steps)
                    for s in seeds[: args.peer_seeds]
                    if peer_key(algo, task.env_id, s, args.steps) not in done
                ]
        print(f"peer: {len(jobs)} run(s) to train", flush=True)
        with ProcessPoolExecutor(max_workers=2) as pool:
            for what, wall in pool.map(_peer_job, jobs):
                print(f"  peer {what}: {wall:.0f} s", flush=True)
        print(f"peer's side: {(time.perf_counter() - start) / 60:.1f} min", flush=True)
    page = write_page(tasks, prefix, args.store, seeds, args.steps, out)
    print(f"-> {page}")


if __name__ == "__main__":
    main()
