"""network.layer_norm (PQN, Gallici et al. 2024): LayerNorm after every hidden layer's linear or conv map,
before its activation, with each agent's own affine; an agent computes in a population exactly as alone,
and layer_norm=false builds the network it always was."""

from __future__ import annotations

import functools
import math

import pytest
import torch
from omegaconf import OmegaConf

from conftest import compose_config
from dqnrepro.fast import backward
from dqnrepro.losses import HuberLoss
from dqnrepro.memory import network_parameters
from dqnrepro.networks import (
    MLP,
    ConvQNetwork,
    StackedLayerNorm,
    flatten_parameters,
    sample_noise,
    select_agents_,
)

SEEDS, B, OBS, A = [5, 6, 7], 8, 4, 3
MINATAR = (10, 10, 4)  # MinAtar's state, channels last


def _mlp(gens, **kwargs):
    return MLP((OBS,), A, len(gens), gens, hidden_sizes=[16, 12], **kwargs)


def _cnn(gens, **kwargs):
    # minatar_cnn's torso with a second conv (so that the norms between convs are covered too)
    return ConvQNetwork(MINATAR, A, len(gens), gens, [[8, 3, 1], [6, 3, 1]], 16, channels_last=True, **kwargs)


FAMILIES = {
    "mlp": _mlp,
    "dueling_mlp": functools.partial(_mlp, dueling=True),
    "noisy_mlp": functools.partial(_mlp, noisy=True),
    "noisy_dueling_mlp": functools.partial(_mlp, noisy=True, dueling=True),
    "cnn": _cnn,
    "dueling_cnn": functools.partial(_cnn, dueling=True),
    "noisy_cnn": functools.partial(_cnn, noisy=True),
}


def _gens(seeds, offset=0):
    return [torch.Generator().manual_seed(s + offset) for s in seeds]


def _norms(net):
    return [m for m in net.modules() if isinstance(m, StackedLayerNorm)]


@torch.no_grad()
def _perturb_norms(net, seeds):
    """Each agent's norms away from their (1, 0) init, drawn from that agent's own generator."""
    for k, gen in enumerate(_gens(seeds, 1000)):
        for norm in _norms(net):
            norm.weight[k].copy_(1 + 0.5 * torch.randn(norm.weight.shape[1:], generator=gen))
            norm.bias[k].copy_(0.3 * torch.randn(norm.bias.shape[1:], generator=gen))


def _obs(family, k, batch=B):
    g = torch.Generator().manual_seed(99)
    if "cnn" in family:
        return (torch.rand(k, batch, *MINATAR, generator=g) < 0.3).float()  # MinAtar's 0/1 channels
    return torch.randn(k, batch, OBS, generator=g)


def test_a_stacked_layer_norm_is_the_formula_on_hand_worked_rows():
    norm = StackedLayerNorm(2, 4)
    norm.reset_parameters(_gens([0, 1]))
    assert torch.equal(norm.weight, torch.ones(2, 1, 4)) and torch.equal(norm.bias, torch.zeros(2, 1, 4))
    assert norm.eps == 1e-5
    with torch.no_grad():
        norm.weight[1] = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
        norm.bias[1] = torch.tensor([[0.5, 0.0, -0.5, 1.0]])
    x = torch.tensor(
        [[[1.0, 2.0, 3.0, 6.0], [5.0, 5.0, 5.0, 5.0]], [[1.0, 2.0, 3.0, 6.0], [0.0, 0.0, 0.0, 0.002]]]
    )
    # row [1, 2, 3, 6]: mean 3, deviations -2, -1, 0, 3, (biased) variance (4 + 1 + 0 + 9) / 4 = 3.5
    s = math.sqrt(3.5 + 1e-5)
    row = [-2 / s, -1 / s, 0.0, 3 / s]
    # row [0, 0, 0, 0.002]: mean 0.0005, variance (3 * 0.0005^2 + 0.0015^2) / 4 = 7.5e-7, where eps 1e-5
    # weighs (flax's 1e-6 or no eps would give other numbers)
    t = math.sqrt(7.5e-7 + 1e-5)
    tiny = [-0.0005 / t, -0.0005 / t, -0.0005 / t, 0.0015 / t]
    expected = torch.tensor(
        [
            [row, [0.0, 0.0, 0.0, 0.0]],  # agent 0: weight 1, bias 0; a constant row normalises to 0
            [
                [0.5 + 1 * row[0], 0.0 + 2 * row[1], -0.5 + 3 * row[2], 1.0 + 4 * row[3]],
                [0.5 + 1 * tiny[0], 0.0 + 2 * tiny[1], -0.5 + 3 * tiny[2], 1.0 + 4 * tiny[3]],
            ],
        ]
    )
    torch.testing.assert_close(norm(x), expected, rtol=1e-5, atol=1e-6)
    # the conv form: each position's channels, agent 1's affine
    image = x[1].T.reshape(1, 4, 1, 2)  # [B=1, C=4, H=1, W=2]: position (0, w) holds row w of x[1]
    torch.testing.assert_close(norm.channels(image, 1)[0, :, 0, :].T, expected[1], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_an_agent_with_layer_norm_computes_and_learns_bit_identically_alone(family):
    build = FAMILIES[family]
    population = build(_gens(SEEDS), layer_norm=True)
    _perturb_norms(population, SEEDS)
    obs = _obs(family, len(SEEDS))
    upstream = torch.randn(len(SEEDS), B, A, generator=torch.Generator().manual_seed(3))
    if "noisy" in family:
        sample_noise(population, _gens(SEEDS, 500))
    out = population(obs)
    (out * upstream).sum().backward()
    with torch.no_grad():  # the acting path (activations in place) gives the same numbers
        assert torch.equal(population(obs), out)
    for k, seed in enumerate(SEEDS):
        alone = build(_gens([seed]), layer_norm=True)
        _perturb_norms(alone, [seed])
        if "noisy" in family:
            sample_noise(alone, _gens([seed], 500))
        alone_out = alone(obs[k : k + 1])
        assert torch.equal(out[k], alone_out[0]), (family, k)
        (alone_out * upstream[k : k + 1]).sum().backward()
        for (name, p), q in zip(population.named_parameters(), alone.parameters(), strict=True):
            assert torch.equal(p[k], q[0]), (family, k, name)
            assert torch.equal(p.grad[k], q.grad[0]), (family, k, name)
            if "norms" in name or "norm." in name:
                assert p.grad[k].abs().sum() > 0, (family, k, name)  # the norms' affine learns


def test_a_noisy_layer_normed_agent_is_the_same_alone_on_few_rows_too():
    # fewer than NOISY_ROWS_FOR_WEIGHTS rows (acting) take the noisy layers' other product
    population = FAMILIES["noisy_mlp"](_gens(SEEDS), layer_norm=True)
    sample_noise(population, _gens(SEEDS, 500))
    obs = _obs("noisy_mlp", len(SEEDS), batch=2)
    out = population(obs)
    for k, seed in enumerate(SEEDS):
        alone = FAMILIES["noisy_mlp"](_gens([seed]), layer_norm=True)
        sample_noise(alone, _gens([seed], 500))
        assert torch.equal(out[k], alone(obs[k : k + 1])[0])


@pytest.mark.parametrize("family", ["mlp", "dueling_cnn"])
def test_flattened_and_selected_agents_keep_their_norms(family):
    build = FAMILIES[family]
    population = build(_gens(SEEDS), layer_norm=True)
    _perturb_norms(population, SEEDS)
    flat = flatten_parameters(population)
    select_agents_(population, flat, torch.tensor([2, 0]))
    assert flat.shape[0] == 2
    obs = _obs(family, 2)
    out = population(obs)
    for row, seed in enumerate([SEEDS[2], SEEDS[0]]):
        alone = build(_gens([seed]), layer_norm=True)
        _perturb_norms(alone, [seed])
        assert torch.equal(out[row], alone(obs[row : row + 1])[0])


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_without_layer_norm_the_network_is_the_one_built_without_the_option(family):
    build = FAMILIES[family]
    before = build(_gens(SEEDS))  # as every preset built it before the option existed
    off = build(_gens(SEEDS), layer_norm=False)
    assert not _norms(off) and not off.layer_norm
    assert [(n, p.shape) for n, p in off.named_parameters()] == [
        (n, p.shape) for n, p in before.named_parameters()
    ]
    assert list(off.state_dict()) == list(before.state_dict())
    assert [type(m) for m in off.modules()] == [type(m) for m in before.modules()]
    for p, q in zip(off.parameters(), before.parameters(), strict=True):
        assert torch.equal(p, q)  # the same initialisation draws
    obs = _obs(family, len(SEEDS))
    if "noisy" in family:
        sample_noise(off, _gens(SEEDS, 500))
        sample_noise(before, _gens(SEEDS, 500))
    assert torch.equal(off(obs), before(obs))
    # with layer norm: the same linear and conv layers, drawn alike, and the norms besides
    on = build(_gens(SEEDS), layer_norm=True)
    kept = {n: p for n, p in on.named_parameters() if "norm" not in n}
    assert list(kept) == [n for n, _ in before.named_parameters()]
    assert all(torch.equal(kept[n], p) for n, p in before.named_parameters())


def _linear(name, i, o, noisy=False):
    sigma = [(f"{name}.weight_sigma", (1, i, o)), (f"{name}.bias_sigma", (1, 1, o))] if noisy else []
    return [(f"{name}.weight", (1, i, o)), (f"{name}.bias", (1, 1, o)), *sigma]


def _dueling(i, width, noisy=False):
    return [
        *_linear("head.value_hidden", i, width, noisy),
        *_linear("head.value_out", width, 1, noisy),
        *_linear("head.advantage_hidden", i, width, noisy),
        *_linear("head.advantage_out", width, A, noisy),
    ]


CONVS = [("convs.0.weight", (1, 8, 4, 3, 3)), ("convs.0.bias", (1, 8))]
CONVS += [("convs.1.weight", (1, 6, 8, 3, 3)), ("convs.1.bias", (1, 6))]
FEATURES = 6 * 6 * 6  # 10x10 -> 8x8 -> 6x6 positions of 6 channels
# the parameters each family had before layer_norm existed, in their order
BEFORE = {
    "mlp": [*_linear("hidden.0", OBS, 16), *_linear("hidden.1", 16, 12), *_linear("head", 12, A)],
    "dueling_mlp": [*_linear("hidden.0", OBS, 16), *_dueling(16, 12)],
    "noisy_mlp": [*_linear("hidden.0", OBS, 16, True), *_linear("hidden.1", 16, 12, True)]
    + _linear("head", 12, A, True),
    "noisy_dueling_mlp": [*_linear("hidden.0", OBS, 16, True), *_dueling(16, 12, True)],
    "cnn": [*CONVS, *_linear("hidden", FEATURES, 16), *_linear("head", 16, A)],
    "dueling_cnn": [*CONVS, *_dueling(FEATURES, 16)],
    "noisy_cnn": [*CONVS, *_linear("hidden", FEATURES, 16, True), *_linear("head", 16, A, True)],
}
KNOWN_LAYERS = {"StackedLinear", "StackedNoisyLinear", "StackedConv2d", "DuelingHead", "ModuleList"}


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_without_layer_norm_the_parameters_and_modules_are_those_of_before(family):
    for net in (FAMILIES[family](_gens([0])), FAMILIES[family](_gens([0]), layer_norm=False)):
        assert [(n, tuple(p.shape)) for n, p in net.named_parameters()] == BEFORE[family]
        children = [m for m in net.modules() if m is not net]
        assert {type(m).__name__ for m in children} <= KNOWN_LAYERS
        assert all(len(m) for m in children if isinstance(m, torch.nn.ModuleList))  # none registered empty


@pytest.mark.parametrize(
    ("family", "widths"),
    [
        ("mlp", [16, 12]),  # two hidden layers
        ("dueling_mlp", [16, 12, 12]),  # the first hidden layer, then each stream's (as wide as the last)
        ("cnn", [8, 6, 16]),  # each conv's channels, then the fc hidden layer
        ("dueling_cnn", [8, 6, 16, 16]),  # each conv's channels, then each stream's hidden layer
    ],
)
def test_one_layer_norm_per_hidden_layer_and_none_on_the_output(family, widths):
    net = FAMILIES[family](_gens([0]), layer_norm=True)
    assert sorted(norm.weight.shape[-1] for norm in _norms(net)) == sorted(widths)


def test_an_mlp_is_dense_layer_norm_relu_and_a_plain_output_layer():
    net = _mlp(_gens(SEEDS), layer_norm=True)
    _perturb_norms(net, SEEDS)
    obs = _obs("mlp", len(SEEDS))
    for k in range(len(SEEDS)):  # agent k through torch's own nn.functional.layer_norm with its affine
        h = obs[k]
        for layer, norm in zip(net.hidden, net.hidden_norms, strict=True):
            h = h @ layer.weight[k] + layer.bias[k]
            h = torch.relu(
                torch.nn.functional.layer_norm(h, h.shape[-1:], norm.weight[k, 0], norm.bias[k, 0])
            )
        q = h @ net.head.weight[k] + net.head.bias[k]
        torch.testing.assert_close(net(obs)[k], q, rtol=1e-5, atol=1e-6)


def test_a_conv_torso_normalises_each_positions_channels_as_flax_on_nhwc():
    net = _cnn(_gens(SEEDS), layer_norm=True)
    _perturb_norms(net, SEEDS)
    obs = _obs("cnn", len(SEEDS))
    ln = torch.nn.functional.layer_norm
    for k in range(len(SEEDS)):
        h = obs[k]  # [B, H, W, C], as flax's convolutions see it
        for conv, norm in zip(net.convs, net.conv_norms, strict=True):
            h = torch.nn.functional.conv2d(h.permute(0, 3, 1, 2), conv.weight[k], conv.bias[k], conv.stride)
            h = h.permute(0, 2, 3, 1)  # NHWC: nn.LayerNorm normalises the last axis, the channels
            h = torch.relu(ln(h, h.shape[-1:], norm.weight[k, 0], norm.bias[k, 0]))
        h = h.permute(0, 3, 1, 2).flatten(1) @ net.hidden.weight[k] + net.hidden.bias[k]
        h = torch.relu(ln(h, h.shape[-1:], net.hidden_norm.weight[k, 0], net.hidden_norm.bias[k, 0]))
        q = h @ net.head.weight[k] + net.head.bias[k]
        torch.testing.assert_close(net(obs)[k], q, rtol=1e-5, atol=1e-5)


def test_the_hand_written_backward_leaves_layer_norm_to_autograd():
    assert backward.supports(_mlp(_gens([0])), HuberLoss())
    assert not backward.supports(_mlp(_gens([0]), layer_norm=True), HuberLoss())


@pytest.mark.parametrize("network", ["mlp", "dueling_mlp", "minatar_cnn"])
def test_the_presets_say_layer_norm_false_and_the_memory_estimate_counts_the_norms(network):
    obs_shape = MINATAR if network == "minatar_cnn" else (OBS,)
    counts = {}
    for on in (False, True):
        cfg = compose_config([f"network={network}", f"network.layer_norm={str(on).lower()}"])
        assert cfg.network.layer_norm is on
        counts[on] = network_parameters(cfg, obs_shape, A)
    assert compose_config([f"network={network}"]).network.layer_norm is False
    gens = _gens([0])
    kwargs = OmegaConf.to_container(compose_config([f"network={network}"]).network)
    del kwargs["_target_"]
    cls = ConvQNetwork if network == "minatar_cnn" else MLP
    net = cls(obs_shape, A, 1, gens, **{**kwargs, "layer_norm": True})
    assert counts[True] - counts[False] == sum(p.numel() for m in _norms(net) for p in m.parameters()) > 0
