"""Exploration schedules, target updates and reward clips against hand-worked numbers."""

import math

import numpy as np
import pytest
import torch

from dqnrepro.clocks import Clock, EpisodeEnds
from dqnrepro.exploration import (
    Boltzmann,
    ConstantEpsilon,
    ExponentialDecay,
    LinearDecay,
    epsilon_greedy,
    softmax_policy,
)
from dqnrepro.networks import MLP
from dqnrepro.reward_clip import ClipReward, NoClip, SignReward
from dqnrepro.target_update import HardUpdate, SoftAndHardUpdate, SoftUpdate

NO_EPISODE_END = EpisodeEnds.one_each([-1, -1])


def test_exponential_is_the_papers_formula():
    s = ExponentialDecay(start=0.9, end=0.1, decay_steps=10)
    assert s.epsilon(0) == pytest.approx(0.9)
    assert s.epsilon(10) == pytest.approx(0.1 + 0.8 * math.exp(-1))
    assert s.epsilon(50) == pytest.approx(0.1 + 0.8 * math.exp(-5))  # ~0.105: effectively constant 0.1


def test_linear_with_warmup_in_env_steps():
    s = LinearDecay(start=1.0, end=0.1, decay_steps=100, warmup_steps=50)
    assert [s.epsilon(t) for t in (0, 50, 100, 150, 10_000)] == pytest.approx([1.0, 1.0, 0.55, 0.1, 0.1])


def test_constant_and_range_checks():
    assert ConstantEpsilon(0.2).epsilon(123456) == 0.2
    with pytest.raises(ValueError, match=r"end \(1.5\)"):
        LinearDecay(end=1.5)
    with pytest.raises(ValueError, match="decay_steps"):
        ExponentialDecay(decay_steps=0)


def test_boltzmann_is_the_softmax_of_q_over_the_temperature():
    # Q = (1, 2, 3) at T = 1: exp(q) / sum = (0.0900, 0.2447, 0.6652); at T = 2 the gaps halve
    q = np.array([[[1.0, 2.0, 3.0]]])
    np.testing.assert_allclose(softmax_policy(q, np.array([1.0]))[0, 0], [0.09003057, 0.24472847, 0.66524096])
    e = np.exp([0.5, 1.0, 1.5])
    np.testing.assert_allclose(softmax_policy(q, np.array([2.0]))[0, 0], e / e.sum())
    # default_rng(0) draws 0.637 then 0.270; the cumulative (0.090, 0.335, 1) puts them on actions 2, 1
    rule = Boltzmann()
    two_envs = torch.tensor([[[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]])
    assert rule.select(two_envs, [1.0], [np.random.default_rng(0)]).tolist() == [[2, 1]]


def test_boltzmann_draws_each_action_at_its_probability_from_each_agents_stream():
    q = torch.tensor([[[1.0, 2.0, 3.0]] * 20_000, [[0.0, 0.0, 5.0]] * 20_000])  # two agents, 20k envs
    actions = Boltzmann().select(q, [1.0, 1e-3], [np.random.default_rng(1), np.random.default_rng(2)])
    shares = np.bincount(actions[0], minlength=3) / actions.shape[1]
    np.testing.assert_allclose(shares, [0.0900, 0.2447, 0.6652], atol=0.01)
    assert (actions[1] == 2).all()  # a temperature far below the gaps: greedy
    again = Boltzmann().select(q, [1.0, 1e-3], [np.random.default_rng(1), np.random.default_rng(2)])
    np.testing.assert_array_equal(actions, again)  # repeatable from the streams alone


def test_boltzmanns_temperature_schedule_and_range_checks():
    rule = Boltzmann(start=1.0, end=0.1, decay_steps=100, warmup_steps=50)
    assert [rule.schedule(t) for t in (0, 50, 100, 150, 10_000)] == pytest.approx([1.0, 1.0, 0.55, 0.1, 0.1])
    assert (rule.logged_as, rule.shown_as) == ("temperature", "temp")
    with pytest.raises(ValueError, match=r"end \(0\.0\) must be a temperature > 0"):
        Boltzmann(end=0.0)


def test_an_epsilon_rule_selects_epsilon_greedy_on_the_argmax():
    # the epsilon options act as before the rules saw Q: argmax, then epsilon_greedy's draws
    q = torch.tensor([[[0.0, 1.0], [2.0, 1.0]], [[5.0, 4.0], [0.0, 3.0]]])
    rule = LinearDecay(start=0.5, end=0.5)
    chosen = rule.select(q, [0.5, 0.5], [np.random.default_rng(3), np.random.default_rng(4)])
    expected = epsilon_greedy(
        np.array([[1, 0], [0, 1]]), [0.5, 0.5], 2, [np.random.default_rng(s) for s in (3, 4)]
    )
    np.testing.assert_array_equal(chosen, expected)
    assert rule.logged_as == "epsilon" and rule.schedule(7) == rule.epsilon(7)


def test_epsilon_greedy_uses_each_agents_own_stream():
    greedy = np.array([1, 1])
    assert epsilon_greedy(greedy, 0.0, 2, [np.random.default_rng(0), np.random.default_rng(1)]).tolist() == [
        1,
        1,
    ]
    draws = np.stack(
        [
            epsilon_greedy(greedy, 1.0, 4, [np.random.default_rng(s), np.random.default_rng(s + 1)])
            for s in range(200)
        ]
    )
    assert set(draws.ravel()) == {0, 1, 2, 3}


def _pair(num_agents=2):
    online = MLP((3,), 2, num_agents, [torch.Generator().manual_seed(i) for i in range(num_agents)], [4])
    target = MLP((3,), 2, num_agents, [torch.Generator().manual_seed(10 + i) for i in range(num_agents)], [4])
    return online, target


def _same(a, b, agent):
    return all(torch.equal(p[agent], q[agent]) for p, q in zip(a.parameters(), b.parameters(), strict=True))


def test_hard_update_in_env_steps():
    online, target = _pair()
    rule = HardUpdate(period=3, unit="env_steps")
    rule.maybe_update(Clock.of_rows([2] * 2), NO_EPISODE_END, online, target)
    assert not _same(online, target, 0)
    rule.maybe_update(Clock.of_rows([3] * 2), NO_EPISODE_END, online, target)
    assert _same(online, target, 0) and _same(online, target, 1)


def test_hard_update_in_episodes_copies_only_the_agents_whose_episode_index_is_due():
    online, target = _pair()
    rule = HardUpdate(period=1000, unit="episodes")
    rule.maybe_update(
        Clock.of_rows([7] * 2), EpisodeEnds.one_each([1000, 999]), online, target
    )  # agent 0 ended episode 1000, agent 1 ended 999
    assert _same(online, target, 0) and not _same(online, target, 1)
    rule.maybe_update(
        Clock.of_rows([8] * 2), EpisodeEnds.one_each([-1, 0]), online, target
    )  # episode index 0 is a multiple of 1000 (the paper)
    assert _same(online, target, 1)


def test_hard_update_in_episodes_with_several_envs_per_agent_copies_when_any_ended_index_is_due():
    # E = 2: up to two episodes of an agent end in one iteration; indices (999, 1000) and (1000, 1001)
    # hold a multiple of 1000, (1001, 1002) and (998, 999) do not
    ends = EpisodeEnds(np.array([1000, 1001, 1002, 999, -1]), np.array([2, 2, 2, 2, 0]))
    assert ends.due(1000).tolist() == [True, True, False, False, False]
    assert EpisodeEnds(np.array([0, 1]), np.array([1, 2])).due(1000).tolist() == [True, True]  # index 0
    assert EpisodeEnds.one_each([4, 5, -1]).due(5).tolist() == [False, True, False]


def test_soft_update_hand_worked():
    online, target = _pair(1)
    before = [p.clone() for p in target.parameters()]
    SoftUpdate(tau=0.25, every_env_steps=2).maybe_update(
        Clock.of_rows([1]), EpisodeEnds.one_each([-1]), online, target
    )
    assert all(torch.equal(p, b) for p, b in zip(target.parameters(), before, strict=True))  # not due
    SoftUpdate(tau=0.25, every_env_steps=2).maybe_update(
        Clock.of_rows([2]), EpisodeEnds.one_each([-1]), online, target
    )
    for p, b, o in zip(target.parameters(), before, online.parameters(), strict=True):
        torch.testing.assert_close(p, 0.25 * o + 0.75 * b)


def test_soft_and_hard_is_the_papers_rule():
    online, target = _pair(1)
    before = [p.clone() for p in target.parameters()]
    rule = SoftAndHardUpdate(tau=0.5, every_env_steps=1, period=1000, unit="episodes")
    rule.maybe_update(Clock.of_rows([1]), EpisodeEnds.one_each([-1]), online, target)
    for p, b, o in zip(target.parameters(), before, online.parameters(), strict=True):
        torch.testing.assert_close(p, 0.5 * o + 0.5 * b)
    rule.maybe_update(Clock.of_rows([2]), EpisodeEnds.one_each([0]), online, target)
    assert _same(online, target, 0)


def test_target_update_rejects_bad_settings():
    with pytest.raises(ValueError, match="unit"):
        HardUpdate(10, "frames")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tau"):
        SoftUpdate(tau=0.0)


def test_reward_clips():
    r = np.array([-3.0, -0.5, 0.0, 0.2, 7.0])
    assert NoClip().transform(r).tolist() == pytest.approx(r.tolist())
    assert ClipReward(-1, 1).transform(r).tolist() == pytest.approx([-1, -0.5, 0, 0.2, 1])
    assert SignReward().transform(r).tolist() == [-1, -1, 0, 1, 1]
    assert SignReward().transform(r).dtype == np.float32
    with pytest.raises(ValueError, match="low"):
        ClipReward(2, 1)
