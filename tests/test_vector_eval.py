"""eval.envs: an agent's evaluation episodes played on E envs at once, one forward of the network per
step for all of them. Env i plays episodes i, i + E, ... from its own first-reset seed, so the episodes
are those E single-env evaluations would play, reported in episode order; E = 1 is the evaluation as it
always was (its seeds are the same: tests/test_characterisation.py holds its fingerprints)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import compose_config
from dqnrepro.build import build_components
from dqnrepro.config.trained import trained_config
from dqnrepro.evaluation import Evaluator
from dqnrepro.seeding import env_seeds, numpy_generators, stream_seed

SEEDS = [3, 4]


def _components(overrides: list[str]):
    cfg = compose_config(["+experiment=cartpole", f"num_seeds={len(SEEDS)}", f"seed={SEEDS[0]}", *overrides])
    trained = trained_config(cfg, [])
    return build_components(trained.composed, trained.settings, SEEDS, torch.device("cpu"))


def _one_env_evaluator(components, agent: int, seed: int) -> Evaluator:
    """Agent ``agent``'s evaluation on one env whose first reset takes ``seed`` (every other row idle)."""
    envs = [components.spec.make(None) for _ in SEEDS]
    seeds = [seed if k == agent else stream_seed(s, "eval") for k, s in enumerate(SEEDS)]
    evaluator = components.evaluator
    return Evaluator(
        envs, seeds, numpy_generators(SEEDS, "eval"), evaluator.obs_shape, evaluator.obs_dtype, "cpu"
    )


def test_e_envs_play_the_episodes_of_e_single_env_evaluations_in_episode_order():
    episodes, E = 7, 3
    vector = _components([f"eval.envs={E}", f"eval.episodes={episodes}"])
    assert len(vector.evaluator.envs) == len(SEEDS) * E
    returns = vector.evaluator.run(vector.learner, [0, 1], [0, 1], episodes, 0.0)
    assert all(r.shape == (episodes,) for r in returns.values())
    for k, s in enumerate(SEEDS):
        for i, seed in enumerate(env_seeds(s, E, "eval")):
            alone = _one_env_evaluator(vector, k, seed)
            share = len(range(i, episodes, E))  # env i plays episodes i, i + E, ...
            played = alone.run(vector.learner, [k], [k], share, 0.0)[k]
            np.testing.assert_array_equal(returns[k][i::E], played)
    assert len({float(x) for r in returns.values() for x in r}) > 2  # the envs' episodes differ


def test_one_env_per_agent_is_the_evaluation_it_always_was():
    components = _components(["eval.episodes=4"])
    assert components.evaluator.envs_per_agent == 1
    assert [components.evaluator._next_seed[k] for k in range(2)] == [stream_seed(s, "eval") for s in SEEDS]


def test_the_recorded_episodes_are_the_first_by_index_each_with_its_frames():
    E, record = 3, 2
    components = _components([f"eval.envs={E}", "eval.episodes=5", "eval.video=true"])
    returns = components.evaluator.run(components.learner, [1], [1], 5, 0.0, record, 10_000, 64)
    videos = components.evaluator.recorded[1]
    assert len(videos) == record
    # CartPole pays 1 per step: an episode of return R shows R + 1 frames (its reset, then each step)
    assert [len(v) for v in videos] == [int(r) + 1 for r in returns[1][:record]]


@pytest.mark.parametrize("value", [0, 11])
def test_more_envs_than_episodes_or_none_is_refused_by_name(value: int):
    from dqnrepro.errors import ConfigError

    with pytest.raises(ConfigError, match=r"eval\.envs"):
        _components([f"eval.envs={value}", "eval.episodes=10"] if value else ["eval.envs=0"])
