"""``plan=true``: the cost model on hand-worked numbers, the launch's jobs as Hydra expands them, and a real
plan that pilots the real loop and writes nothing at all."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from dqnrepro.config import CONF_DIR
from dqnrepro.expansion import jobs_of
from dqnrepro.launch_time import (
    Estimate,
    Shape,
    Timings,
    estimate,
    job_seconds,
    launch_estimate,
    launch_seconds,
    search_estimate,
    steps_range,
)

ROOT = Path(__file__).resolve().parents[1]


def shape(**changes) -> Shape:
    base = dict(
        agents=2,
        rows=2,
        envs=1,
        budget_steps=1000,
        budget_episodes=None,
        stop_when_solved=False,
        update_every=4,
        update_starts=200,
        update_steps=2,
        eval_every=500,
        eval_episodes=3,
        max_episode_steps=100,
        checkpoint_every=400,
    )
    return Shape(**{**base, **changes})


def timings(**changes) -> Timings:
    base = dict(
        startup_s=5.0,
        iteration_s=0.001,
        update_s=0.01,
        periodic_eval_step_s=0.0001,
        final_eval_step_s=0.0002,
        checkpoint_s=0.5,
        train_episode_steps=20.0,
        eval_episode_steps=10.0,
        memory_bytes=1,
        iterations=100,
        updates=50,
    )
    return Timings(**{**base, **changes})


def test_a_jobs_phases_follow_its_schedule_not_the_pilots_rate():
    parts = job_seconds(shape(), timings(), steps=1000, eval_steps=50)
    assert parts["start-up"] == 5.0
    assert parts["acting"] == pytest.approx(1000 * 0.001)  # 1000 iterations of both rows
    # learning from step 200: (1000 - 200) // 4 = 200 phases of 2 updates
    assert parts["learning"] == pytest.approx(200 * 2 * 0.01)
    # 2 periodic evaluations (at 500 and 1000) and the final one: 2 agents x 3 episodes x 50 steps
    assert parts["evaluation"] == pytest.approx(2 * 3 * 50 * (2 * 0.0001 + 0.0002))
    assert parts["checkpoints"] == pytest.approx(2 * 0.5)  # at 400 and 800


def test_envs_per_agent_and_queued_seeds_change_the_iterations():
    # 4 envs per agent: 250 iterations; 4 seeds on 2 rows: two waves of them
    parts = job_seconds(shape(envs=4, agents=4), timings(), steps=1000, eval_steps=50)
    assert parts["acting"] == pytest.approx(250 * 2 * 0.001)
    assert parts["learning"] == pytest.approx(200 * 2 * 2 * 0.01)
    # an update every env step with 8 envs per agent: one phase per iteration, not eight
    parts = job_seconds(shape(envs=8, update_every=1), timings(), steps=1000, eval_steps=50)
    assert parts["learning"] == pytest.approx(100 * 2 * 0.01)


def test_a_budget_that_may_end_early_is_a_range_centred_on_the_ledger():
    fixed = steps_range(shape(), timings(), [])
    assert fixed == (1000, 1000, 1000)
    s = shape(stop_when_solved=True)
    assert steps_range(s, timings(), []) == (500, 750, 1000)  # its first periodic eval to the budget
    assert steps_range(s, timings(), [600, 900, 700, 5000]) == (500, 900, 1000)  # median, capped
    episodes = shape(budget_steps=None, budget_episodes=30)
    assert steps_range(episodes, timings(), []) == (600, 1800, 3000)  # 30 x 20 steps to 30 x 100


def test_the_estimates_range_spans_short_and_long_greedy_episodes():
    e = estimate(shape(), timings())
    assert e.low < e.point < e.high
    assert e.point == pytest.approx(sum(e.parts.values()))
    assert e.high - e.low == pytest.approx(2 * 3 * (100 - 10) * (2 * 0.0001 + 0.0002))


def test_jobs_start_as_lanes_come_free_in_hydras_order():
    assert launch_seconds([10, 10, 10, 10], 2) == 20
    assert launch_seconds([30, 10, 10, 10], 2) == 30
    assert launch_seconds([5, 5, 5], 1) == 15


def test_a_launch_lays_each_end_of_its_jobs_ranges_on_the_lanes_and_a_search_rounds_its_trials():
    jobs = [Estimate(5, 10, 20, {}), Estimate(5, 10, 20, {}), Estimate(1, 30, 40, {})]
    launch = launch_estimate(jobs, 2)
    assert (launch.low, launch.point, launch.high) == (6, 40, 60)
    search = search_estimate([Estimate(5, 10, 20, {}), Estimate(1, 30, 40, {})], trials=5, lanes=2)
    assert (search.low, search.point, search.high) == (3, 60, 120)  # 3 rounds of 2 trials at once


def _config(overrides: list[str]):
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return compose("train", overrides=overrides, return_hydra_config=True)


def test_a_multirun_expands_as_hydras_basic_sweeper_does():
    config = _config(["+experiment=cartpole", "plan=true"])
    config.hydra.overrides.task = ["+experiment=cartpole", "seed=0,1", "learner=dqn,qr", "plan=true"]
    jobs, mode = jobs_of(config, multirun=True)
    assert mode == "basic"
    assert jobs == [
        ["+experiment=cartpole", "seed=0", "learner=dqn"],
        ["+experiment=cartpole", "seed=0", "learner=qr"],
        ["+experiment=cartpole", "seed=1", "learner=dqn"],
        ["+experiment=cartpole", "seed=1", "learner=qr"],
    ]


def test_an_optuna_search_is_piloted_at_the_corners_of_its_space():
    overrides = ["+experiment=cartpole_tuned", "+hparams_search=cartpole_optuna", "plan=true"]
    config = _config(overrides)
    config.hydra.overrides.task = overrides
    jobs, mode = jobs_of(config, multirun=True)
    assert mode == "optuna"
    low, high = jobs
    assert "agent.batch_size=32" in low and "agent.batch_size=128" in high
    assert "network.hidden_sizes=[64,64]" in low and "network.hidden_sizes=[256,256]" in high


@pytest.mark.slow
def test_plan_pilots_the_real_loop_and_writes_nothing(tmp_path):
    """A two-job multirun planned in an empty folder: the estimate is printed, exit 0, and the folder,
    the store it names and Hydra's sweep folder stay empty."""
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{tmp_path}/store/mlflow.db"}
    cmd = [sys.executable, "-m", "dqnrepro.train", "-m", "+experiment=cartpole", "seed=range(0,5000)"]
    cmd += ["budget.env_steps=3000", "plan=true"]  # jobs that differ by their seed are composed once
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "plan: 5000 job(s) (basic), 1 distinct to pilot" in done.stdout
    assert "the launch: about" in done.stdout
    assert list(tmp_path.iterdir()) == []  # no store, no multirun/ folder, no log


def test_a_failing_plan_never_trains_in_its_place(tmp_path):
    """Hydra only warns about a callback's exception and would run the job: plan exits non-zero."""
    cmd = [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole", "plan=maybe"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "plan" in done.stderr and list(tmp_path.iterdir()) == []


def test_plan_pilots_a_preset_from_the_users_own_config_dir(tmp_path):
    presets = tmp_path / "conf" / "experiment"
    presets.mkdir(parents=True)
    (presets / "mine.yaml").write_text(
        "# @package _global_\ndefaults:\n  - /experiment/cartpole\nbudget:\n  env_steps: 3000\n"
    )
    work = tmp_path / "work"
    work.mkdir()
    cmd = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        f"--config-dir={tmp_path / 'conf'}",
        "+experiment=mine",
        "plan=true",
    ]
    done = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "3,000 env steps" in done.stdout and "nothing was trained or written" in done.stdout, done.stdout[
        -1500:
    ]
    assert list(work.iterdir()) == []


def test_a_plan_says_memory_in_mib_below_a_gib_and_why_a_range_is_wide():
    from dqnrepro.launch_time import why_wide
    from dqnrepro.plan import memory_text

    assert memory_text(3 * 2**20) == "3 MiB" and memory_text(2.5 * 2**30) == "2.50 GiB"  # never "0.00 GiB"
    assert why_wide(shape(), evals_vary=False, ledger_rows=0) == ""  # a fixed budget: no range to explain
    solved = why_wide(shape(stop_when_solved=True), evals_vary=False, ledger_rows=10)
    assert solved == (
        "an agent may stop at its first evaluation at the bar (budget.stop_when_solved); "
        "the point is the median of 10 ledger row(s) of these settings"
    )
    episodes = why_wide(shape(budget_episodes=50), evals_vary=True, ledger_rows=0)
    assert "the budget is in episodes" in episodes
    assert "between the pilot's length and the env's limit" in episodes
    assert episodes.endswith("the point is midway (no ledger row of these settings)")
