"""Same config and seed: identical numbers. Different seeds: different numbers."""

import numpy as np
import pytest
import torch

from conftest import SMOKE, options
from dqnrepro.checkpoint import load_checkpoint

SHORT = [*SMOKE, "budget.env_steps=600", "eval.episodes=3"]


def _history(client, run_id, key):
    return [(m.step, m.value) for m in client.get_metric_history(run_id, key)]


def test_same_seed_gives_identical_metrics_and_different_seeds_differ(train, client):
    a = train(["+experiment=cartpole_corrected", "num_seeds=2", "seed=11", *SHORT], study="det-a")
    b = train(["+experiment=cartpole_corrected", "num_seeds=2", "seed=11", *SHORT], study="det-b")
    for x, y in zip(a.agents, b.agents, strict=True):
        np.testing.assert_array_equal(x.episode_returns, y.episode_returns)
        assert x.final_eval_mean == y.final_eval_mean
        assert _history(client, x.run_id, "train/loss") == _history(client, y.run_id, "train/loss")
        assert _history(client, x.run_id, "train/q_mean") == _history(client, y.run_id, "train/q_mean")
    # the two agents of one population (seeds 11 and 12) are different agents
    assert not np.array_equal(a.agents[0].episode_returns, a.agents[1].episode_returns)
    assert _history(client, a.agents[0].run_id, "train/loss") != _history(
        client, a.agents[1].run_id, "train/loss"
    )


def test_an_agent_trains_the_same_alone_as_inside_a_population(train):
    population = train(["+experiment=cartpole_corrected", "num_seeds=3", "seed=20", *SHORT], study="pop")
    alone = train(["+experiment=cartpole_corrected", "num_seeds=1", "seed=21", *SHORT], study="alone")
    np.testing.assert_array_equal(population.agents[1].episode_returns, alone.agents[0].episode_returns)
    assert population.agents[1].final_eval_mean == alone.agents[0].final_eval_mean
    # bit for bit: any rounding difference would grow until the returns differ in longer runs
    weights = [load_checkpoint(r.agents[k].checkpoint)["online"] for r, k in ((population, 1), (alone, 0))]
    for name, tensor in weights[0].items():
        assert torch.equal(tensor, weights[1][name]), name


@pytest.mark.parametrize("rule", options("exploration"))
def test_every_exploration_rule_acts_the_same_alone_as_inside_a_population(train, rule):
    # each agent's actions from its own stream and its own row's schedule value, whatever the rule
    population = train(
        ["+experiment=cartpole_corrected", f"exploration={rule}", "num_seeds=2", "seed=40", *SHORT]
    )
    alone = train(["+experiment=cartpole_corrected", f"exploration={rule}", "num_seeds=1", "seed=41", *SHORT])
    np.testing.assert_array_equal(population.agents[1].episode_returns, alone.agents[0].episode_returns)
    assert population.agents[1].final_eval_mean == alone.agents[0].final_eval_mean


def test_agents_that_finish_early_are_dropped_without_changing_the_others(train):
    # An episode budget: the three agents finish at different env steps, and each time one does, the
    # learner and the replay drop it. Every agent must still train exactly as it does alone.
    args = ["+experiment=cartpole_paper", *SMOKE, "budget.episodes=25", "eval.episodes=2"]
    population = train([*args, "num_seeds=3", "seed=30"], study="drop")
    steps = [a.summary["env_steps"] for a in population.agents]
    assert len(set(steps)) == 3, f"the agents should finish at different steps: {steps}"
    for k, seed in enumerate((30, 31, 32)):
        alone = train([*args, "num_seeds=1", f"seed={seed}"], study=f"drop-alone{seed}")
        np.testing.assert_array_equal(population.agents[k].episode_returns, alone.agents[0].episode_returns)
        assert population.agents[k].final_eval_mean == alone.agents[0].final_eval_mean
        assert population.agents[k].summary["env_steps"] == alone.agents[0].summary["env_steps"]
