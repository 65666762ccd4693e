"""The network options, each a torso over ``QNetwork``: its own settings, its layers and ``features``;
the head and the flags every network shares are ``QNetwork``'s.

Interface: ``MLP`` (``network=mlp``, ``dueling_mlp``) and ``ConvQNetwork`` (``nature_cnn``,
``minatar_cnn``), registered as ``dqnrepro.networks.MLP`` and ``dqnrepro.networks.ConvQNetwork``, the
names configs, policy files and settings hashes know them by. A new torso is one class like these:
registered with ``@register("network")``, its settings in its constructor and the shared ones passed on
as ``**head``, its layers registered before ``add_head``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from dqnrepro.networks.qnetwork import QNetwork, check_sizes
from dqnrepro.networks.stacked import StackedConv2d, StackedLayerNorm, torso_activation
from dqnrepro.registry import register


@register("network", name="dqnrepro.networks.MLP")
class MLP(QNetwork):
    """Fully connected Q-network: obs -> hidden_sizes (activation) -> n_actions.

    ``dueling=True`` splits the last hidden layer into the value and advantage streams of the dueling
    architecture (Wang et al. 2016), each as wide as that layer. ``noisy=True`` makes every layer a
    noisy one (Fortunato et al. 2018) with ``sigma0``; ``atoms`` > 1 (set by distributional learners)
    gives ``[..., n_actions, atoms]`` outputs. ``layer_norm=True``: every hidden layer is linear ->
    LayerNorm -> activation (PQN's Dense -> LayerNorm -> ReLU), the dueling streams' too.
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        n_actions: int,
        num_agents: int = 1,
        init_generators: Sequence[torch.Generator] | None = None,
        hidden_sizes: Sequence[int] = (128, 128),
        **head: Any,
    ) -> None:
        super().__init__(n_actions, num_agents, **head)
        self.obs_dims = len(obs_shape)
        widths = [math.prod(obs_shape), *check_sizes(hidden_sizes)]
        stream_width = None  # no hidden layer in the Q head: the torso's last layer is the features
        if self.dueling:  # the last hidden layer becomes the two streams
            widths, stream_width = widths[:-1], widths[-1]
        trunk = [self.kind.linear(i, o) for i, o in zip(widths[:-1], widths[1:], strict=True)]
        self.hidden = nn.ModuleList(trunk)
        self.trunk = trunk  # the same layers, typed, for the hot loops below
        norms = [StackedLayerNorm(num_agents, o) for o in widths[1:]] if self.layer_norm else []
        if norms:  # registered only with layer norm: without it, the module as it always was
            self.hidden_norms = nn.ModuleList(norms)
        self.trunk_norms = norms  # the same, typed; one per trunk layer, or none
        self.add_head(widths[-1], stream_width, init_generators)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.flatten(start_dim=obs.dim() - self.obs_dims).float()
        activation, norms = torso_activation(self.activation_name), self.trunk_norms
        for j, layer in enumerate(self.trunk):  # a plain layer(x) minus Module.__call__
            x = layer(x) if self.noisy else torch.baddbmm(layer.bias, x, layer.weight)
            x = activation(norms[j](x) if norms else x)
        return x


def _check_image(obs_shape: Sequence[int], conv_layers: Sequence[Sequence[int]]) -> None:
    if len(obs_shape) != 3:
        raise ValueError(
            f"obs_shape ({tuple(obs_shape)}) is not an image; a ConvQNetwork needs [C, H, W] "
            "(or [H, W, C] with channels_last) observations, e.g. an Atari or MinAtar env"
        )
    if not conv_layers or any(len(layer) != 3 or min(layer) < 1 for layer in conv_layers):
        raise ValueError(f"conv_layers ({conv_layers}) must list [out_channels, kernel, stride] >= 1")


def _conv_shapes(
    obs_shape: Sequence[int], conv_layers: Sequence[Sequence[int]], channels_last: bool
) -> list[tuple[int, int, int]]:
    """(channels, height, width) of the observations, then after each conv layer (no padding)."""
    channels, height, width = (obs_shape[2], *obs_shape[:2]) if channels_last else obs_shape
    shapes = [(channels, height, width)]
    for out_channels, kernel, stride in conv_layers:
        height, width = (height - kernel) // stride + 1, (width - kernel) // stride + 1
        if height < 1 or width < 1:
            raise ValueError(f"conv_layers ({conv_layers}) shrink obs_shape {tuple(obs_shape)} to nothing")
        shapes.append((out_channels, height, width))
    return shapes


@register("network", name="dqnrepro.networks.ConvQNetwork")
class ConvQNetwork(QNetwork):
    """Convolutional Q-network for image observations: conv layers, one fully connected hidden layer,
    then the Q head (or, with ``dueling=True``, value and advantage streams that replace that hidden
    layer, as in Wang et al. 2016). ``conv_layers`` lists ``[out_channels, kernel, stride]`` per layer
    (no padding). ``input_scale`` multiplies the observations (1/255 for uint8 frames);
    ``channels_last`` reads ``[H, W, C]`` observations (MinAtar's layout) instead of ``[C, H, W]``.
    The options ``nature_cnn`` and ``minatar_cnn`` set the papers' layers. ``layer_norm=True``: each
    conv's output normalised over its channels at every position, and the hidden layer (or the dueling
    streams') over its units, before the activation (PQN's conv torso).
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        n_actions: int,
        num_agents: int = 1,
        init_generators: Sequence[torch.Generator] | None = None,
        conv_layers: Sequence[Sequence[int]] = ((32, 8, 4), (64, 4, 2), (64, 3, 1)),
        hidden_size: int = 512,
        input_scale: float = 1.0,
        channels_last: bool = False,
        **head: Any,
    ) -> None:
        _check_image(obs_shape, conv_layers)
        check_sizes([hidden_size], "hidden_size")
        super().__init__(n_actions, num_agents, **head)
        self.input_scale, self.channels_last = float(input_scale), channels_last
        shapes = _conv_shapes(obs_shape, conv_layers, channels_last)
        convs = [
            StackedConv2d(num_agents, channels, out_channels, kernel, stride)
            for (channels, _, _), (out_channels, kernel, stride) in zip(shapes[:-1], conv_layers, strict=True)
        ]
        self.convs = nn.ModuleList(convs)
        norms = (
            [StackedLayerNorm(num_agents, conv.weight.shape[1]) for conv in convs] if self.layer_norm else []
        )
        if norms:  # registered only with layer norm: without it, the module as it always was
            self.conv_norms = nn.ModuleList(norms)
        self.torso_norms = norms  # the same, typed; one per conv layer, or none
        # the fc hidden layer is the head's (or, dueling, each stream's): IQN's embedding meets the convs'
        self.add_head(math.prod(shapes[-1]), hidden_size, init_generators)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        k, lead = obs.shape[0], obs.shape[1:-3]  # [K, B..., *obs_shape]
        out = self.head_forward(self.features(obs.reshape(k, -1, *obs.shape[-3:])))
        return out.reshape(k, *lead, *out.shape[2:])

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations ``[K, B, *obs_shape]`` -> flattened conv features ``[K, B, D]``."""
        k = obs.shape[0]
        x = obs.float()
        if self.input_scale != 1.0:
            x = x * self.input_scale
        if self.channels_last:
            x = x.permute(0, 1, 4, 2, 3)
        features, activation, norms = [], torso_activation(self.activation_name), self.torso_norms
        last = len(self.convs) - 1
        for agent in range(k):
            h = x[agent].contiguous(memory_format=torch.channels_last)
            for j, conv in enumerate(self.convs):
                h = conv(h, agent)
                h = norms[j].channels(h, agent) if norms else h
                h = activation(_in_chw(h) if j == last else h)
            features.append(h.flatten(1))  # [B, C * H * W] in (C, H, W) order
        return torch.stack(features)  # [K, B, features]


class _GradientChannelsLast(torch.autograd.Function):
    """The identity, whose backward hands on its gradient in channels-last layout: the layout the
    layers below met when the last activation ran on the channels-last conv output, so their
    reductions (a layer norm's affine gradient) sum in the same order and give the same bits."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor) -> torch.Tensor:
        return x.view_as(x)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        return grad.contiguous(memory_format=torch.channels_last)


def _in_chw(h: torch.Tensor) -> torch.Tensor:
    """The last conv output ``[B, C, H, W]`` (channels-last in memory) copied to (C, H, W) order before
    its activation, not after: the activation and its backward then run on contiguous tensors (a
    mixed-layout ReLU backward was the torso's slowest kernel), and the flattening after it is a view.
    The same values and gradients, bit for bit (tests/test_network_state_dict.py)."""
    if torch.is_grad_enabled() and h.requires_grad:
        h = _GradientChannelsLast.apply(h)
    return h.contiguous()
