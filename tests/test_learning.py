"""Learning itself: real CartPole-v1 trainings with fixed seeds reach a greedy evaluation of >= 475 (the
distributional learners, on a shorter budget, well above a random policy)."""

import pytest

from conftest import SMALL_DISTRIBUTIONAL

SOLVED = 475  # Gymnasium's reward_threshold for CartPole-v1


@pytest.mark.slow
def test_cartpole_tuned_solves_with_fixed_seeds(train, client):
    # Seed 400 solves, as did every seed of its check (the YAML header has the counts).
    result = train(["+experiment=cartpole_tuned", "seed=400"])
    for agent in result.agents:
        assert agent.final_eval_mean >= SOLVED, (agent.seed, agent.final_eval_mean)
        assert client.get_run(agent.run_id).data.metrics["summary/solved"] == 1.0
        # the first ten episodes come before learning starts, at epsilon near 1: ~22 steps, a random policy's
        first10 = agent.episode_returns[:10].mean()
        assert agent.summary["last100_mean"] > 2 * first10  # training improved too, not only the eval


@pytest.mark.slow
def test_cartpole_preset_learns_with_a_fixed_seed(train):
    # The cartpole preset solves about 4 seeds in 10 (docs/zoo.md), so whether one seed solves is luck,
    # and the CPU's kernels change the luck (seed 0: 500 on an Intel Xeon, 319.5 on an AMD EPYC). What
    # holds on any machine: its greedy policy balances ten times as long as a random one (~22 steps).
    result = train(["+experiment=cartpole", "seed=0"])
    agent = result.agents[0]
    assert agent.final_eval_mean >= 220, agent.final_eval_mean
    assert agent.summary["last100_mean"] > 2 * agent.episode_returns[:10].mean()


@pytest.mark.slow
@pytest.mark.parametrize("name", SMALL_DISTRIBUTIONAL)
def test_each_distributional_learner_learns_cartpole(train, name):
    # the cartpole preset's schedule on 8k env steps: a random policy lasts ~22 steps
    result = train(["+experiment=cartpole", *SMALL_DISTRIBUTIONAL[name], "budget.env_steps=8000", "seed=0"])
    agent = result.agents[0]
    assert agent.final_eval_mean >= 100, agent.final_eval_mean
    assert agent.summary["last100_mean"] > 2 * agent.episode_returns[:10].mean()


@pytest.mark.slow
def test_acrobot_learns_to_swing_up(train):
    # the acrobot preset on a fifth of its budget: a random policy almost never swings up within the
    # 500-step limit (return -500); a learned one does it in about a hundred steps
    result = train(["+experiment=acrobot", "budget.env_steps=20000", "seed=0"])
    agent = result.agents[0]
    # seed 0 ends at -229.6: most greedy episodes swing up in ~100 steps, a few still time out
    assert agent.final_eval_mean >= -300, agent.final_eval_mean
    assert agent.summary["last100_mean"] > agent.episode_returns[:5].mean() + 100
