"""The population axis: K agents in one update are exactly K independent single-agent updates."""

import functools

import numpy as np
import pytest
import torch

from dqnrepro.fast import backward
from dqnrepro.learners import clip_grad_norm_per_agent_
from dqnrepro.learners.dqn import DQNLearner, td_loss
from dqnrepro.losses import HuberLoss, MSELoss
from dqnrepro.networks import MLP, ConvQNetwork, flatten_parameters
from dqnrepro.replay import Batch

K, B, OBS, A = 3, 8, 4, 2
DuelingMLP = functools.partial(MLP, dueling=True)


def _net(cls, seeds):
    return cls(
        (OBS,), A, len(seeds), [torch.Generator().manual_seed(s) for s in seeds], hidden_sizes=[16, 16]
    )


def _learner(cls, seeds, double=False):
    def adamw(params):
        return torch.optim.AdamW(params, lr=1e-2, amsgrad=True)

    learner = DQNLearner(
        network=_net(cls, seeds),
        make_optimizer=adamw,
        loss=HuberLoss(),
        gamma=0.99,
        double_dqn=double,
        grad_clip_norm=0.5,
    )
    with torch.no_grad():  # a target unlike the online network, so that the target's role shows
        learner.flat_target.copy_(flatten_parameters(_net(cls, [s + 100 for s in seeds])))
    return learner


def _batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    return Batch(
        obs=torch.randn(K, B, OBS, generator=g),
        action=torch.randint(0, A, (K, B), generator=g),
        reward=torch.randn(K, B, generator=g),
        next_obs=torch.randn(K, B, OBS, generator=g),
        terminated=torch.rand(K, B, generator=g) < 0.2,
        truncated=torch.rand(K, B, generator=g) < 0.2,
    )


def _agent_batch(batch, k):
    return Batch(*(None if t is None else t[k : k + 1] for t in batch))


def test_network_init_of_an_agent_does_not_depend_on_the_population():
    population = _net(MLP, [5, 6, 7])
    alone = _net(MLP, [6])
    for p, q in zip(population.parameters(), alone.parameters(), strict=True):
        assert torch.equal(p[1], q[0])


def test_k_agent_updates_equal_k_single_agent_updates():
    for cls in (MLP, DuelingMLP):
        for double in (False, True):
            seeds = [0, 1, 2]
            population = _learner(cls, seeds, double)
            singles = [_learner(cls, [s], double) for s in seeds]
            for step in range(5):
                batch = _batch(step)
                stats = population.update(batch)
                for k, single in enumerate(singles):
                    single_stats = single.update(_agent_batch(batch, k))
                    torch.testing.assert_close(stats.loss[k : k + 1], single_stats.loss)
            for k, single in enumerate(singles):
                for p, q in zip(population.online.parameters(), single.online.parameters(), strict=True):
                    torch.testing.assert_close(p[k], q[0], rtol=1e-4, atol=1e-5)


def test_agents_never_share_gradients():
    learner = _learner(MLP, [0, 1, 2])
    batch = _batch()
    poisoned = Batch(
        batch.obs, batch.action, batch.reward.clone(), batch.next_obs, batch.terminated, batch.truncated
    )
    poisoned.reward[1] = 1e6  # only agent 1's data changes
    grads = []
    for b in (batch, poisoned):
        learner.compute_grads(b)
        grads.append([p.grad.clone() for p in learner.online.parameters()])
    for g_clean, g_poisoned in zip(*grads, strict=True):
        assert torch.equal(g_clean[0], g_poisoned[0]) and torch.equal(g_clean[2], g_poisoned[2])
        assert not torch.equal(g_clean[1], g_poisoned[1])


def test_gradient_norm_is_clipped_per_agent():
    p = torch.nn.Parameter(torch.zeros(2, 2))
    p.grad = torch.tensor([[3.0, 4.0], [0.3, 0.4]])  # agent norms 5 and 0.5
    norms = clip_grad_norm_per_agent_([p], max_norm=1.0)
    np.testing.assert_allclose(norms.numpy(), [5.0, 0.5], rtol=1e-6)
    np.testing.assert_allclose(p.grad.numpy(), [[0.6, 0.8], [0.3, 0.4]], rtol=1e-5)


def test_dueling_head_is_value_plus_centred_advantage():
    net = _net(DuelingMLP, [0])
    obs = torch.randn(1, 5, OBS)
    value = net.head.value(net.features(obs))
    q = net(obs)
    torch.testing.assert_close(q.mean(-1, keepdim=True), value)
    assert not backward.supports(net, HuberLoss())  # the streams go through autograd


def _cnn(seeds, obs_shape=(4, 12, 12), **kwargs):
    gens = [torch.Generator().manual_seed(s) for s in seeds]
    return ConvQNetwork(obs_shape, A, len(seeds), gens, [[8, 4, 2], [8, 3, 1]], 16, **kwargs)


def test_conv_agents_are_independent_and_match_a_plain_convolution():
    for dueling in (False, True):
        population, alone = _cnn([0, 1, 2], dueling=dueling), _cnn([1], dueling=dueling)
        obs = torch.randint(0, 255, (3, B, 4, 12, 12), dtype=torch.uint8)
        torch.testing.assert_close(population(obs)[1:2], alone(obs[1:2]))
        if not dueling:  # agent 1 through torch's own layers with its weights
            h = obs[1].float()
            for conv in population.convs:
                h = torch.relu(torch.nn.functional.conv2d(h, conv.weight[1], conv.bias[1], conv.stride))
            h = torch.relu(h.flatten(1) @ population.hidden.weight[1] + population.hidden.bias[1])
            q = h @ population.head.weight[1] + population.head.bias[1]
            torch.testing.assert_close(population(obs)[1], q, rtol=1e-4, atol=1e-5)
    # a gradient through agent 0's Q-values reaches agent 0's parameters alone
    net = _cnn([0, 1])
    net(torch.rand(2, B, 4, 12, 12))[0].sum().backward()
    for p in net.parameters():
        assert p.grad[0].abs().sum() > 0 and not p.grad[1].any()


def test_conv_network_reads_channels_last_and_scales_input():
    first = _cnn([0], input_scale=0.5)
    last = _cnn([0], (12, 12, 4), input_scale=0.5, channels_last=True)
    obs = torch.rand(1, B, 4, 12, 12)
    torch.testing.assert_close(first(obs), last(obs.permute(0, 1, 3, 4, 2)))
    torch.testing.assert_close(first(obs), _cnn([0])(obs * 0.5))
    with pytest.raises(ValueError, match="obs_shape"):
        ConvQNetwork((4,), A, 1)


def test_the_hand_written_gradient_of_the_td_loss_equals_autograd_of_it():
    """The fast path (dqnrepro.fast.backward) against the plain one: autograd of learners.dqn.td_loss,
    with and without PER's importance weights."""
    for activation in ("relu", "tanh"):
        for loss in (HuberLoss(), MSELoss()):
            for weights in (None, torch.rand(K, B) + 0.1):
                gens = [torch.Generator().manual_seed(s) for s in range(K)]
                net = MLP((OBS,), A, K, gens, [16, 16], activation=activation)
                assert backward.supports(net, loss)
                b = _batch(3)
                target = torch.randn(K, B) * 2  # errors both inside and outside Huber's [-1, 1]
                q_tm1 = net(b.obs).gather(-1, b.action.unsqueeze(-1)).squeeze(-1)
                plain = td_loss(q_tm1, target, loss, weights)
                expected = torch.autograd.grad(plain.sum(), list(net.parameters()))
                flatten_parameters(net)
                value, fast_q = backward.td_loss_and_grads(net, b.obs, b.action, target, loss, weights)
                torch.testing.assert_close(fast_q, q_tm1.detach())
                torch.testing.assert_close(value, plain.detach())
                for p, g in zip(net.parameters(), expected, strict=True):
                    torch.testing.assert_close(p.grad, g, rtol=1e-5, atol=1e-7)


def test_flat_parameters_are_the_layers_storage():
    net = _net(MLP, [0, 1])
    before = [p.detach().clone() for p in net.parameters()]
    flat = flatten_parameters(net)
    n = sum(p[0].numel() for p in before)
    assert flat.shape[0] == 2 and n <= flat.shape[1] < n + 64 and not flat[:, n:].any()  # zero padding
    for p, old in zip(net.parameters(), before, strict=True):
        torch.testing.assert_close(p, old)  # values moved over
    with torch.no_grad():
        flat.add_(1.0)  # what an optimiser step does
    for p, old in zip(net.parameters(), before, strict=True):
        torch.testing.assert_close(p, old + 1.0)


def test_manual_and_autograd_updates_train_the_same_weights():
    manual = _learner(MLP, [0, 1, 2])
    generic = _learner(MLP, [0, 1, 2])
    generic.fast_backward = False
    assert manual.fast_backward
    for step in range(10):
        a, g = manual.update(_batch(step)), generic.update(_batch(step))
        torch.testing.assert_close(a.loss, g.loss, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(manual.flat_online, generic.flat_online, rtol=1e-5, atol=1e-6)
    assert not torch.equal(manual.flat_online, _learner(MLP, [0, 1, 2]).flat_online)  # it did learn


def test_dropping_agents_leaves_the_others_training_as_before():
    population = _learner(MLP, [0, 1, 2])
    singles = {k: _learner(MLP, [s]) for k, s in enumerate([0, 1, 2])}
    for step in range(3):
        batch = _batch(step)
        population.update(batch)
        for k, single in singles.items():
            single.update(_agent_batch(batch, k))
    population.keep_agents(torch.tensor([2, 0]))  # agent 1 is done; Adam's moments go with each agent
    assert population.num_agents == 2 and population.flat_online.grad.shape == population.flat_online.shape
    for step in range(3, 6):
        batch = _batch(step)
        population.update(Batch(*(None if t is None else t[[2, 0]] for t in batch)))
        for k in (2, 0):
            singles[k].update(_agent_batch(batch, k))
    for row, k in enumerate((2, 0)):
        online = singles[k].flat_online[0]
        torch.testing.assert_close(population.flat_online[row], online, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(population.flat_target[row], singles[k].flat_target[0])
