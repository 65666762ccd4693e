"""The conv torso's memory layouts are a speed choice, never a numerics one: ``ConvQNetwork`` gives the
same bits, forward and every gradient, as the plain formulation of the same network (each agent's conv,
its layer norm over the channels, the activation on the channels-last output, then the flattening),
in fp32 and under bf16 autocast, alone and in a population, for MinAtar's torso with and without layer
norm and for a stride-2 stack like the Nature network's."""

from __future__ import annotations

import copy

import pytest
import torch

from dqnrepro.networks import ConvQNetwork

A = 3
TORSOS = {  # name -> (obs shape, conv layers, hidden, channels_last, layer_norm)
    "minatar_ln": ((10, 10, 4), [[16, 3, 1]], 32, True, True),
    "minatar": ((10, 10, 4), [[16, 3, 1]], 32, True, False),
    "two_convs_ln": ((10, 10, 4), [[8, 3, 1], [6, 3, 1]], 16, True, True),
    "strided": ((4, 20, 20), [[8, 4, 2], [8, 3, 1]], 16, False, False),
}


def plain_features(net: ConvQNetwork, obs: torch.Tensor) -> torch.Tensor:
    """The torso written plainly: the formulation the layouts of ``ConvQNetwork.features`` must match."""
    x = obs.float() * net.input_scale
    if net.channels_last:
        x = x.permute(0, 1, 4, 2, 3)
    features = []
    for agent in range(obs.shape[0]):
        h = x[agent].contiguous(memory_format=torch.channels_last)
        for j, conv in enumerate(net.convs):
            h = conv(h, agent)
            h = net.activation(net.torso_norms[j].channels(h, agent) if net.torso_norms else h)
        features.append(h.flatten(1))
    return torch.stack(features)


def _nets(name: str, agents: int) -> tuple[ConvQNetwork, ConvQNetwork]:
    shape, convs, hidden, channels_last, layer_norm = TORSOS[name]
    gens = [torch.Generator().manual_seed(11 + k) for k in range(agents)]
    net = ConvQNetwork(
        shape, A, agents, gens, convs, hidden, channels_last=channels_last, layer_norm=layer_norm
    )
    plain = copy.deepcopy(net)
    plain.features = lambda obs: plain_features(plain, obs)  # type: ignore[method-assign]
    return net, plain


@pytest.mark.parametrize("name", sorted(TORSOS))
@pytest.mark.parametrize("agents", [1, 3])
@pytest.mark.parametrize("dtype", [None, torch.bfloat16], ids=["fp32", "bf16"])
def test_the_torso_gives_the_plain_formulations_bits(name: str, agents: int, dtype: torch.dtype | None):
    net, plain = _nets(name, agents)
    shape = TORSOS[name][0]
    obs = (torch.rand(agents, 16, *shape, generator=torch.Generator().manual_seed(3)) < 0.2).float()
    action = torch.randint(0, A, (agents, 16), generator=torch.Generator().manual_seed(4))
    target = torch.randn(agents, 16, generator=torch.Generator().manual_seed(5))
    for model in (net, plain):
        with torch.autocast("cpu", dtype=dtype or torch.bfloat16, enabled=dtype is not None):
            q = model(obs).gather(-1, action.unsqueeze(-1)).squeeze(-1)
        ((q.float() - target) ** 2).mean(-1).sum().backward()
    for (key, fast), (_, reference) in zip(net.named_parameters(), plain.named_parameters(), strict=True):
        assert fast.grad is not None and torch.equal(fast.grad, reference.grad), key
    with torch.inference_mode():  # acting and targets: the in-place activations' path
        for rows in (1, 7, 64):
            more = (torch.rand(agents, rows, *shape) < 0.2).float()
            assert torch.equal(net(more), plain(more)), rows
