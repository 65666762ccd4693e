"""Replay ring buffer and the transitions that reach it from real Gymnasium vector envs."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from conftest import SMOKE
from dqnrepro.envs import EnvSpec, final_observations
from dqnrepro.replay import UniformReplay


def _add(replay, value, num_agents=2):
    obs = np.full((num_agents, 3), value, dtype=np.float32)
    replay.add(
        obs,
        np.full(num_agents, value % 2),
        np.full(num_agents, float(value)),
        obs + 0.5,
        np.full(num_agents, value == 4),
        np.full(num_agents, value == 5),
    )


def test_ring_buffer_wraps_around_keeping_the_newest():
    replay = UniformReplay(capacity=4, num_agents=2, obs_shape=(3,))
    for v in range(6):
        _add(replay, v)
    assert len(replay) == 4 and replay.pos == 2
    # slots 0 and 1 were overwritten by transitions 4 and 5
    assert replay.reward[0].tolist() == [4.0, 5.0, 2.0, 3.0]
    assert replay.terminated[1].tolist() == [True, False, False, False]
    assert replay.truncated[1].tolist() == [False, True, False, False]  # stored apart from terminated


def test_sampling_is_seeded_per_agent_and_gathers_matching_rows():
    def sampled(seeds):
        replay = UniformReplay(4, 2, (3,), sample_generators=[np.random.default_rng(s) for s in seeds])
        for v in range(6):
            _add(replay, v)
        return replay.sample(16)

    a, b, c = sampled([1, 2]), sampled([1, 2]), sampled([1, 3])
    assert a.obs.shape == (2, 16, 3) and a.action.shape == (2, 16) and a.action.dtype == torch.int64
    assert torch.equal(a.reward, b.reward)
    assert torch.equal(a.reward[0], c.reward[0]) and not torch.equal(a.reward[1], c.reward[1])
    # each sampled row is one stored transition: obs, next_obs, reward, action belong together
    torch.testing.assert_close(a.obs[..., 0], a.reward)
    torch.testing.assert_close(a.next_obs[..., 0], a.reward + 0.5)
    assert set(a.reward.unique().tolist()) <= {2.0, 3.0, 4.0, 5.0}


def test_state_dict_round_trip():
    replay = UniformReplay(4, 1, (3,), sample_generators=[np.random.default_rng(0)])
    for v in range(3):
        _add(replay, v, 1)
    state = replay.state_dict()
    other = UniformReplay(4, 1, (3,), sample_generators=[np.random.default_rng(99)])
    other.load_state_dict(state)
    assert torch.equal(other.sample(8).reward, replay.sample(8).reward)


def test_capacity_must_be_positive():
    with pytest.raises(ValueError, match=r"capacity \(0\)"):
        UniformReplay(0)


def test_truncated_transition_stores_the_true_final_observation():
    """Same-step autoreset: the stored next_obs of a time-limit cut is the last real state, not a reset."""
    spec = EnvSpec(id="CartPole-v1", success_score=500, solved_score=475, max_episode_steps=5)
    envs = spec.make_vector(2)
    reference = gym.make("CartPole-v1", max_episode_steps=5)
    obs, _ = envs.reset(seed=[7, 8])
    ref_obs, _ = reference.reset(seed=7)
    np.testing.assert_array_equal(obs[0], ref_obs)
    replay = UniformReplay(16, 2, (4,))
    for t in range(5):
        actions = np.array([t % 2, t % 2])
        next_obs, reward, terminated, truncated, info = envs.step(actions)
        ref_next, *_ = reference.step(int(actions[0]))
        done = terminated | truncated
        replay.add(obs, actions, reward, final_observations(next_obs, done, info), terminated, truncated)
        obs = next_obs
    assert truncated.all() and not terminated.any()
    np.testing.assert_allclose(
        replay.observations.next_obs[0, 4].numpy(), ref_next
    )  # the final state, bootstrappable
    assert not np.allclose(obs[0], ref_next)  # the env itself already moved on to a new episode
    assert replay.truncated[:, 4].all() and not replay.terminated[:, 4].any()


def test_dropping_agents_keeps_the_others_transitions_and_sampling_streams():
    def replay_of(n):
        replay = UniformReplay(8, n, (3,), sample_generators=[np.random.default_rng(s) for s in range(n)])
        for v in range(5):
            obs = np.arange(n, dtype=np.float32)[:, None].repeat(3, 1) * 100 + v  # agent k's values: 100k + v
            replay.add(obs, np.zeros(n, dtype=np.int64), obs[:, 0], obs, np.zeros(n, bool), np.zeros(n, bool))
        return replay

    population, alone = replay_of(3), replay_of(3)
    population.keep_agents(np.array([2, 0]))  # agent 1 finished; the order given is the new order
    assert population.num_agents == 2 and population.observations.obs.shape == (2, 8, 3)
    np.testing.assert_array_equal(population.reward[:, :5].numpy(), alone.reward[[2, 0], :5].numpy())
    _add(population, 7, num_agents=2)  # writes go on at the shared position
    assert population.reward[:, 5].tolist() == [7.0, 7.0] and len(population) == 6
    batch = population.sample(16)
    expected = [alone.rngs[2].integers(0, 6, 16), alone.rngs[0].integers(0, 6, 16)]
    for row, k in enumerate((2, 0)):  # each survivor keeps drawing from its own generator
        idx = expected[row]
        rewards = np.where(idx == 5, 7.0, 100.0 * k + idx)
        np.testing.assert_array_equal(batch.reward[row].numpy(), rewards)


def _trajectory(capacity, n_step, gamma=0.5):
    """One agent, steps t = 0..8 with reward t + 1; step 2 terminates, step 4 is cut by a time limit."""
    replay = UniformReplay(capacity, 1, (1,), n_step=n_step, gamma=gamma)
    for t in range(9):
        obs = np.array([[float(t)]], dtype=np.float32)
        replay.add(
            obs, np.array([t % 2]), np.array([t + 1.0]), obs + 0.5, np.array([t == 2]), np.array([t == 4])
        )
    return replay


def test_n_step_returns_on_a_hand_worked_trajectory():
    replay = _trajectory(capacity=16, n_step=3)
    # sampled step -> (discounted reward sum, steps summed, step whose next_obs/flags are used)
    expected = {
        0: (1 + 0.5 * 2 + 0.25 * 3, 3, 2),  # ends with step 2's termination, which counts
        1: (2 + 0.5 * 3, 2, 2),  # across the termination: stops after step 2
        3: (4 + 0.5 * 5, 2, 4),  # across the truncation: stops after step 4, bootstraps from it
        5: (6 + 0.5 * 7 + 0.25 * 8, 3, 7),  # mid-episode: three full steps
        7: (8 + 0.5 * 9, 2, 8),  # cut at the newest stored step
        8: (9, 1, 8),
    }
    batch = replay.gather(np.array([list(expected)]))
    for j, (t, (reward, steps, last)) in enumerate(expected.items()):
        assert batch.obs[0, j, 0].item() == t and batch.action[0, j].item() == t % 2
        assert batch.reward[0, j].item() == pytest.approx(reward)
        assert batch.n_steps[0, j].item() == steps
        assert batch.next_obs[0, j, 0].item() == last + 0.5
        assert batch.terminated[0, j].item() == (last == 2) and batch.truncated[0, j].item() == (last == 4)


def test_n_step_windows_wrap_around_the_ring_and_one_step_is_unchanged():
    wrapped = _trajectory(capacity=6, n_step=3)  # steps 6, 7, 8 overwrote slots 0, 1, 2
    batch = wrapped.gather(np.array([[5, 2]]))  # step 5 (window 5, 6, 7 across the ring's end), step 8
    assert batch.reward[0].tolist() == [pytest.approx(6 + 0.5 * 7 + 0.25 * 8), 9.0]
    assert batch.n_steps[0].tolist() == [3, 1] and batch.next_obs[0, :, 0].tolist() == [7.5, 8.5]
    one = _trajectory(capacity=16, n_step=1).gather(np.array([[0, 2, 4]]))
    assert one.n_steps is None and one.reward[0].tolist() == [1.0, 3.0, 5.0]


def _n_step_reference(replay, k, t):
    """Agent k's n-step transition from slot t, step by step in plain Python."""
    reward, steps, slot = 0.0, 0, t
    newest = (replay.pos - 1) % replay.capacity
    for j in range(replay.n_step):
        slot = (t + j) % replay.capacity
        reward += replay.gamma**j * float(replay.reward[k, slot])
        steps += 1
        if replay.terminated[k, slot] or replay.truncated[k, slot] or slot == newest:
            break
    return reward, steps, slot


def test_n_step_windows_of_every_agent_match_a_step_by_step_reference():
    # three agents with different episode ends on a wrapped ring; then with the middle agent dropped
    g = np.random.default_rng(7)
    replay = UniformReplay(11, 3, (2,), n_step=4, gamma=0.9)
    for _ in range(30):
        obs = g.random((3, 2), dtype=np.float32)
        ends = g.random((2, 3)) < 0.2
        replay.add(obs, g.integers(0, 4, 3), g.random(3), obs + 1, ends[0], ends[1] & ~ends[0])
    for agents in ([0, 1, 2], [2, 0]):
        if len(agents) == 2:
            replay.keep_agents(np.array(agents))
        indices = np.stack([np.arange(11)] * len(agents))
        batch = replay.gather(indices)
        for row in range(len(agents)):
            for t in range(11):
                reward, steps, last = _n_step_reference(replay, row, t)
                assert batch.reward[row, t].item() == pytest.approx(reward, rel=1e-6)
                assert batch.n_steps[row, t].item() == steps
                assert torch.equal(batch.obs[row, t], replay.observations.obs[row, t])
                assert batch.action[row, t] == replay.action[row, t]
                assert torch.equal(batch.next_obs[row, t], replay.observations.next_obs[row, last])
                assert batch.terminated[row, t] == replay.terminated[row, last]
                assert batch.truncated[row, t] == replay.truncated[row, last]


def test_the_learner_discounts_an_n_step_bootstrap_by_gamma_to_the_n():
    from dqnrepro.learners.dqn import DQNLearner
    from dqnrepro.losses import HuberLoss
    from dqnrepro.networks import MLP, flatten_parameters

    net = MLP((1,), 2, 1, [torch.Generator().manual_seed(0)], [8])
    learner = DQNLearner(network=net, make_optimizer=torch.optim.Adam, loss=HuberLoss(), gamma=0.5)
    with torch.no_grad():  # a target unlike the online network
        learner.flat_target.copy_(
            flatten_parameters(MLP((1,), 2, 1, [torch.Generator().manual_seed(1)], [8]))
        )
    batch = _trajectory(capacity=16, n_step=3, gamma=0.5).gather(np.array([[0, 3, 5]]))
    q_next = learner.target(batch.next_obs).max(-1).values[0]
    target = learner.td_target(batch)[0]
    # step 0's window ends in a termination (no bootstrap); steps 3 and 5 bootstrap 2 and 3 steps later
    expected = batch.reward[0] + torch.tensor([0.0, 0.5**2, 0.5**3]) * q_next
    torch.testing.assert_close(target, expected)


def test_a_short_training_with_n_step_returns(train, client):
    result = train(["+experiment=cartpole_corrected", *SMOKE, "replay.n_step=3", "agent.double_dqn=true"])
    agent = result.agents[0]
    run = client.get_run(agent.run_id)
    assert run.data.params["replay.n_step"] == "3" and run.info.status == "FINISHED"
    losses = [m.value for m in client.get_metric_history(agent.run_id, "train/loss")]
    assert losses and all(np.isfinite(losses))
