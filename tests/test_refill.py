"""Refilling populations: a job holds more seeds than rows (``population_size`` < ``num_seeds``); when an
agent finishes, the next seed takes its row. Each agent keeps its own clocks (env steps, updates, the
optimiser's step count, the lr schedule), so a seed trains bit for bit as it does alone, whether it held
a row from the start or entered a refilled one."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from mlflow.tracking import MlflowClient

from conftest import SMOKE, subprocess_env
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.envs import EnvSpec, step_only_active


def _same_agent(population, k, alone) -> None:
    a, b = population.agents[k], alone.agents[0]
    assert a.seed == b.seed
    np.testing.assert_array_equal(a.episode_returns, b.episode_returns)
    assert a.final_eval_mean == b.final_eval_mean
    for key in ("env_steps", "updates"):
        assert a.summary[key] == b.summary[key], key
    saved = [load_checkpoint(r.checkpoint) for r in (a, b)]
    for part in ("online", "target"):
        for name, tensor in saved[0][part].items():
            assert torch.equal(tensor, saved[1][part][name]), f"{part}.{name}"
    torch.testing.assert_close(saved[0]["optimizer"], saved[1]["optimizer"], rtol=0, atol=0)
    assert saved[0]["lr_schedule"] == saved[1]["lr_schedule"]


# Episode budgets: agents finish at different env steps, so a queued seed enters while the other row's
# agent is mid-training (rows on different clocks: one row learns while the other is still filling its
# replay, one row's target update is due and not the other's).
EPISODES = ["budget.env_steps=null", "budget.episodes=12", "agent.learning_starts=100"]


@pytest.mark.parametrize(
    "preset",
    [
        # the paper's: soft and hard target updates by episode, AdamW with amsgrad, exponential epsilon
        ["+experiment=cartpole_paper"],
        # the tuned preset's linear lr schedule on each agent's own updates, with prioritized replay
        # (beta on each agent's own env steps) and 3-step returns, a soft target update every 3 env steps
        [
            "+experiment=cartpole_tuned",
            "replay=prioritized",
            "replay.n_step=3",
            "target_update.every_env_steps=3",
            "lr_schedule.total_iters=300",
            "replay.beta_steps=300",
        ],
        # C51 on a noisy network (each agent's noise stream), RMSprop, a hard target update every 40 env
        # steps, periodic evaluation
        [
            "+experiment=rainbow_cartpole",
            "env.num_envs=1",  # one env per agent and no stop: agents end their 12 episodes apart
            "budget.stop_when_solved=false",
            "target_update=hard",
            "target_update.period=40",
            "lr_schedule.total_iters=300",
            "replay.beta_steps=300",
            "optimizer=rmsprop",
            "optimizer.lr=1e-4",
            "eval.every_env_steps=150",
        ],
    ],
    ids=["paper", "tuned_per", "c51_noisy_rmsprop"],
)
def test_a_seed_trains_the_same_alone_as_in_a_refilled_row(train, preset):
    args = [*SMOKE, *preset, *EPISODES, "eval.episodes=2"]
    refilled = train([*args, "num_seeds=4", "population_size=2", "seed=50"], study="refill")
    assert [a.seed for a in refilled.agents] == [50, 51, 52, 53]
    steps = [a.summary["env_steps"] for a in refilled.agents]
    assert steps[0] != steps[1], f"the first two should finish at different env steps: {steps}"
    for k, seed in enumerate((50, 51, 52, 53)):
        alone = train([*args, "num_seeds=1", f"seed={seed}"], study=f"refill-alone{seed}")
        _same_agent(refilled, k, alone)


def test_a_refilling_job_without_mlflow_finishes_every_seed(train):
    result = train(
        [*SMOKE, "+experiment=cartpole_corrected", "num_seeds=3", "population_size=2", "logging.mlflow=false"]
    )
    assert [a.seed for a in result.agents] == [0, 1, 2]
    assert len({a.run_id for a in result.agents}) == 3
    assert result.env_steps == 300  # each agent's own budget, not the loop's 600 steps


def test_only_active_agents_envs_step():
    envs = EnvSpec("CartPole-v1", success_score=500, solved_score=475).make_vector(3)
    active = np.array([True, False, True])  # agent 1 waits for a row (or has finished)
    step_only_active(envs, active)
    envs.reset(seed=[1, 2, 3])
    states = lambda: [e.unwrapped.state.copy() for e in envs.envs]  # noqa: E731
    after_reset, actions = states(), np.zeros(3, dtype=np.int64)
    for _ in range(20):  # action 0 ends CartPole's episodes within ~10 steps: the active envs reset too
        obs, reward, terminated, truncated, _ = envs.step(actions)
        assert not obs[1].any() and reward[1] == 0 and not (terminated[1] or truncated[1])
    now = states()
    np.testing.assert_array_equal(now[1], after_reset[1])  # agent 1's env never stepped
    assert not np.array_equal(now[0], after_reset[0]) and not np.array_equal(now[2], after_reset[2])
    active[1] = True  # the population's own array: agent 1 took a row
    envs.step(actions)
    assert not np.array_equal(states()[1], after_reset[1])


def _train(args: list[str], cwd: Path) -> subprocess.Popen:
    command = [sys.executable, "-m", "dqnrepro.train", *args]
    return subprocess.Popen(
        command, cwd=cwd, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _finish(proc: subprocess.Popen, expect: int = 0) -> str:
    out, _ = proc.communicate(timeout=600)
    assert proc.returncode == expect, out[-3000:]
    return out


def _wait_for_glob(root: Path, pattern: str, proc: subprocess.Popen) -> list[Path]:
    deadline = time.time() + 300
    while time.time() < deadline:
        if found := list(root.glob(pattern)):
            return found
        assert proc.poll() is None, proc.communicate()[0][-3000:]
        time.sleep(0.02)
    raise AssertionError(f"nothing matched {pattern}")


def _same_outputs(a: Path, b: Path, seeds) -> None:
    """Two jobs' folders hold the same episodes and the same final policy, seed by seed."""
    for seed in seeds:
        assert (a / f"seed{seed}" / "episodes.csv").read_text() == (
            b / f"seed{seed}" / "episodes.csv"
        ).read_text()
        policy_a = torch.load(a / f"seed{seed}" / "policy.pt", weights_only=True)["online"]
        policy_b = torch.load(b / f"seed{seed}" / "policy.pt", weights_only=True)["online"]
        for name in policy_a:
            assert torch.equal(policy_a[name], policy_b[name]), name


def _runs(client: MlflowClient, study: str) -> dict:
    experiment = client.get_experiment_by_name("cartpole_paper")
    return {
        r.data.tags["seed"]: r
        for r in client.search_runs([experiment.experiment_id], f"tags.study = '{study}'")
    }


def test_a_refilling_job_stopped_and_resumed_equals_the_uninterrupted_job(tmp_path):
    # Stopped (SIGTERM) just after a queued seed took its row: the checkpoint holds the queue, each row's
    # clock and the runs started so far; resumed, every seed ends as in the uninterrupted job, and the
    # queued seed's run started once, when it entered.
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    args = [
        *SMOKE,
        "+experiment=cartpole_paper",
        "budget.env_steps=null",
        "budget.episodes=30",
        "num_seeds=3",
        "population_size=2",
        "seed=60",
        "checkpoint.every_env_steps=500",
        "logging.progress=false",
        f"tracking_uri={uri}",
    ]
    a = _train([*args, f"output_dir={tmp_path / 'A'}", "study=A"], tmp_path)
    _finish(a)
    b = _train([*args, f"output_dir={tmp_path / 'B'}", "study=B"], tmp_path)
    first = _wait_for_glob(tmp_path / "B", "seed*/policy.pt", b)  # one finished: seed 62 has its row
    b.send_signal(signal.SIGTERM)
    _finish(b, expect=128 + signal.SIGTERM)
    stopped = torch.load(tmp_path / "B" / "checkpoint.pt", weights_only=True)
    assert stopped["entered_at"].tolist()[2] > 0, "seed 62 should have taken a row before the stop"
    assert "" not in stopped["run_ids"]
    client = MlflowClient(uri)
    assert len(_runs(client, "B")) == 3
    _finish(_train([*args, f"resume={tmp_path / 'B' / 'checkpoint.pt'}"], tmp_path))
    a_runs, b_runs = _runs(client, "A"), _runs(client, "B")
    assert len(b_runs) == 3, "a seed's run starts once"
    first_end = min(a_runs[s].info.end_time for s in ("60", "61"))
    assert a_runs["62"].info.start_time >= first_end, "the queued seed's run starts when it takes a row"
    for seed in ("60", "61", "62"):
        assert b_runs[seed].info.status == "FINISHED"
        for name in ("episodes.csv",):
            assert (tmp_path / "A" / f"seed{seed}" / name).read_text() == (
                tmp_path / "B" / f"seed{seed}" / name
            ).read_text()
        policy_a = torch.load(tmp_path / "A" / f"seed{seed}" / "policy.pt", weights_only=True)["online"]
        policy_b = torch.load(tmp_path / "B" / f"seed{seed}" / "policy.pt", weights_only=True)["online"]
        for name in policy_a:
            assert torch.equal(policy_a[name], policy_b[name]), name
        steps = [m.step for m in client.get_metric_history(b_runs[seed].info.run_id, "episode/return")]
        assert steps == list(range(30)), f"seed {seed}: every episode once"
    print(f"stopped after {first[0].parent.name} finished; every seed as uninterrupted")
