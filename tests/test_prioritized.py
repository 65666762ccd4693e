"""Prioritized replay: the sum tree, sampling in proportion to p^alpha, importance-sampling weights."""

import numpy as np
import pytest
import torch

from conftest import SMOKE
from dqnrepro.learners.dqn import DQNLearner
from dqnrepro.losses import HuberLoss
from dqnrepro.networks import MLP
from dqnrepro.replay import PrioritizedReplay, SumTree


def test_sum_tree_sums_updates_and_finds_prefixes():
    tree = SumTree(2, 5)  # 5 leaves round up to 8
    tree.update(np.array([[0, 1, 2, 3, 4], [0, 1, 2, 3, 4]]), np.array([[1.0, 2, 3, 4, 0], [0, 0, 0, 0, 5]]))
    assert tree.total().tolist() == [10.0, 5.0]
    # running sums per tree: [1, 3, 6, 10, 10] and [0, 0, 0, 0, 5]
    found = tree.find(np.array([[0.0, 0.99, 1.0, 2.99, 3.0, 9.99], [0, 1, 2, 3, 4, 4.99]]))
    assert found[0].tolist() == [0, 0, 1, 1, 2, 3] and found[1].tolist() == [4] * 6
    tree.update(np.array([[1, 1], [4, 4]]), np.array([[7.0, 7.0], [1.0, 1.0]]))  # repeated leaves
    assert tree.total().tolist() == [15.0, 1.0] and tree.leaves(np.array([[1], [4]])).tolist() == [
        [7.0],
        [1.0],
    ]


def test_sum_tree_sampling_frequencies_follow_the_leaves():
    tree = SumTree(1, 4)
    tree.update(np.array([[0, 1, 2, 3]]), np.array([[1.0, 2.0, 3.0, 4.0]]))
    rng = np.random.default_rng(0)
    leaves = tree.find(rng.random((1, 200_000)) * 10.0)
    np.testing.assert_allclose(
        np.bincount(leaves[0], minlength=4) / 200_000, [0.1, 0.2, 0.3, 0.4], atol=0.005
    )


def _filled(n=4, alpha=0.5, beta_start=0.4, beta_steps=100):
    replay = PrioritizedReplay(
        16,
        1,
        (1,),
        sample_generators=[np.random.default_rng(0)],
        alpha=alpha,
        beta_start=beta_start,
        beta_steps=beta_steps,
        eps=1e-9,
    )
    for t in range(n):
        obs = np.array([[float(t)]], dtype=np.float32)
        replay.add(obs, np.array([0]), np.array([1.0]), obs, np.array([False]), np.array([False]))
    return replay


def test_new_transitions_get_the_top_priority_and_td_errors_set_the_rest():
    replay = _filled()
    assert replay.tree.leaves(np.array([[0, 1, 2, 3]])).tolist() == [[1.0] * 4]  # max priority 1, alpha 0.5
    batch = replay.sample(4)._replace(indices=np.array([[0, 1, 2, 3]]))
    replay.update_priorities(batch, torch.tensor([[1.0, -4.0, 9.0, 16.0]]))
    np.testing.assert_allclose(replay.tree.leaves(np.array([[0, 1, 2, 3]])), [[1.0, 2.0, 3.0, 4.0]])
    replay.add(
        *(np.zeros((1, 1), np.float32), np.array([0]), np.array([1.0]), np.zeros((1, 1), np.float32)),
        np.array([False]),
        np.array([False]),
    )
    assert replay.tree.leaves(np.array([[4]]))[0, 0] == pytest.approx(4.0)  # sqrt of the largest, 16


def test_sampling_frequencies_match_priorities_to_the_alpha():
    replay = _filled(alpha=0.5)
    replay.update_priorities(
        replay.sample(4)._replace(indices=np.array([[0, 1, 2, 3]])), torch.tensor([[1.0, 4.0, 9.0, 16.0]])
    )
    counts = np.zeros(4)
    for _ in range(2_000):
        counts += np.bincount(replay.sample(64).indices[0], minlength=4)
    np.testing.assert_allclose(counts / counts.sum(), np.array([1, 2, 3, 4]) / 10, atol=0.005)


def test_importance_sampling_weights_on_a_hand_worked_example():
    replay = _filled(alpha=1.0, beta_start=0.5, beta_steps=100)  # after 4 env steps beta = 0.5 + 0.5 * 0.04
    replay.update_priorities(
        replay.sample(4)._replace(indices=np.array([[0, 1, 2, 3]])), torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    )
    assert replay.beta == pytest.approx(0.52)
    # P = 0.1, 0.2, 0.3, 0.4; N = 4: w = (N P)^-0.52 over the batch's largest, that of slot 0
    weights = replay.importance_weights(np.array([[0, 3, 1]]))
    np.testing.assert_allclose(weights, [[1.0, 4.0**-0.52, 2.0**-0.52]], rtol=1e-9)  # 1, 0.4863, 0.6974
    batch = replay.sample(256)
    np.testing.assert_allclose(
        batch.weights[0].numpy(), replay.importance_weights(batch.indices)[0], rtol=1e-6
    )


def test_weights_scale_each_transitions_gradient():
    net = MLP((1,), 2, 1, [torch.Generator().manual_seed(0)], [8])
    learner = DQNLearner(network=net, make_optimizer=torch.optim.SGD, loss=HuberLoss(), gamma=0.9)
    replay = _filled()
    batch = replay.sample(4)
    ones = batch._replace(weights=torch.ones(1, 4))
    learner.compute_grads(ones)
    g_ones = learner.flat_online.grad.clone()
    halves = batch._replace(weights=torch.full((1, 4), 0.5))
    learner.compute_grads(halves)
    torch.testing.assert_close(learner.flat_online.grad, 0.5 * g_ones)
    stats = learner.update(halves)
    assert stats.priority is not None and stats.priority.shape == (1, 4)


def test_a_short_training_with_prioritized_n_step_replay(train, client):
    result = train(
        [
            "+experiment=cartpole_corrected",
            *SMOKE,
            "replay=prioritized",
            "replay.n_step=3",
            "replay.capacity=1000",
        ]
    )
    run = client.get_run(result.agents[0].run_id)
    assert run.info.status == "FINISHED" and run.data.params["replay.alpha"] == "0.6"
    losses = [m.value for m in client.get_metric_history(result.agents[0].run_id, "train/loss")]
    assert losses and all(np.isfinite(losses))
