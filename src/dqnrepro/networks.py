"""Q-networks for a population of K agents.

Interface: an ``nn.Module`` built as ``Network(obs_shape, n_actions, num_agents, init_generators)``,
mapping observations ``[K, B, *obs_shape]`` to Q-values ``[K, B, n_actions]``. Every weight carries a
leading agent axis, so one batched matrix product (``baddbmm``) serves all K agents while their
parameters, and therefore their gradients, stay separate.

What distributional learners ask of a network (the learner sets these at build time):
- ``atoms=N``: ``[K, B, n_actions, N]`` outputs, one value per atom or quantile (dueling combines the
  streams per atom);
- ``features(obs) -> [K, B, D]`` and ``head_forward(x [K, M, D]) -> outputs``: the torso and the head
  apart, so IQN can put its tau embedding between them;
- ``tau_embedding_dim=n`` (IQN): a ``tau_embedding`` layer ``n -> D``; ``quantile_values(network, obs,
  taus)`` then gives each action's values at the sampled fractions.
Noisy networks (Fortunato et al. 2018, ``noisy=true``): every fully connected layer becomes a
``StackedNoisyLinear``; ``sample_noise(generators)`` draws each agent's factorised noise from its own
stream, ``clear_noise()`` leaves the mean weights alone (evaluation).
Layer norm (``layer_norm=true``, as PQN: Gallici et al. 2024, "Simplifying Deep Temporal Difference
Learning"): a ``StackedLayerNorm`` after every hidden layer's linear or conv map, before its activation
(the dueling streams' hidden layers included; never the output layer, nor IQN's tau embedding);
``layer_norm=false`` builds exactly the network without it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import nn

from dqnrepro.registry import declare_interface, register

ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "relu": torch.relu,
    "tanh": torch.tanh,
    "elu": nn.functional.elu,
    "gelu": nn.functional.gelu,
    "silu": nn.functional.silu,
}
# The same activations in place, for outputs nobody else holds (a product's fresh result, with no
# autograd graph): one [K, B, width] tensor fewer to allocate and write per layer.
IN_PLACE: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {"relu": torch.relu_, "tanh": torch.tanh_}


def _activation(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    if name not in ACTIVATIONS:
        raise ValueError(f"activation ({name!r}) is not one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def _torso_activation(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    """The activation a torso applies to each layer's fresh output: in place where no autograd graph
    is being built (acting, target values), else out of place."""
    return IN_PLACE[name] if name in IN_PLACE and not torch.is_grad_enabled() else ACTIVATIONS[name]


def _check_atoms(atoms: int) -> int:
    if int(atoms) < 1:
        raise ValueError(f"atoms ({atoms}) must be >= 1")
    return int(atoms)


def _check_sizes(hidden_sizes: Sequence[int], key: str = "hidden_sizes") -> list[int]:
    sizes = [int(h) for h in hidden_sizes]
    if not sizes or any(h < 1 for h in sizes):
        raise ValueError(f"{key} ({sizes}) must be a non-empty list of positive layer widths")
    return sizes


class StackedLinear(nn.Module):
    """K independent linear layers: ``y[k] = x[k] @ weight[k] + bias[k]``."""

    def __init__(self, num_agents: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_agents, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(num_agents, 1, out_features))

    @torch.no_grad()
    def reset_parameters(self, generators: Sequence[torch.Generator]) -> None:
        # nn.Linear's default init (bound 1/sqrt(fan_in) for weight and bias), drawn per agent from
        # that agent's own generator so an agent's weights do not depend on K.
        bound = 1.0 / math.sqrt(self.weight.shape[1])
        for k, gen in enumerate(generators):
            w = torch.empty(self.weight.shape[1:]).uniform_(-bound, bound, generator=gen)
            b = torch.empty(self.bias.shape[1:]).uniform_(-bound, bound, generator=gen)
            self.weight[k].copy_(w)
            self.bias[k].copy_(b)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


def _signed_sqrt(x: torch.Tensor) -> torch.Tensor:
    """f(x) = sgn(x) sqrt(|x|), the factorised noise's scaling (Fortunato et al. 2018, eq. 11)."""
    return x.sign() * x.abs().sqrt()


NOISY_ROWS_FOR_WEIGHTS = 8  # from this many inputs per agent on, a noisy layer forms its noisy weights


class StackedNoisyLinear(nn.Module):
    """K independent noisy linear layers with factorised Gaussian noise (Fortunato et al. 2018, "Noisy
    Networks for Exploration", sec. 3.2): ``w = mu_w + sigma_w * f(eps_in) f(eps_out)^T``, ``b = mu_b +
    sigma_b * f(eps_out)``. Initialised as the paper's factorised case: mu ~ U(-1/sqrt(p), 1/sqrt(p)),
    sigma = sigma0 / sqrt(p) for p inputs. Without noise drawn (``clear_noise``) it is the linear layer of
    its mean weights."""

    def __init__(self, num_agents: int, in_features: int, out_features: int, sigma0: float = 0.5) -> None:
        super().__init__()
        if not float(sigma0) > 0:
            raise ValueError(f"sigma0 ({sigma0}) must be > 0 for a noisy layer (noisy=false: no noise)")
        self.sigma0 = float(sigma0)
        self.weight = nn.Parameter(torch.empty(num_agents, in_features, out_features))  # mu_w
        self.bias = nn.Parameter(torch.empty(num_agents, 1, out_features))  # mu_b
        self.weight_sigma = nn.Parameter(torch.empty(num_agents, in_features, out_features))
        self.bias_sigma = nn.Parameter(torch.empty(num_agents, 1, out_features))
        self.noise_in: torch.Tensor | None = None  # f(eps_in) [K, in, 1]
        self.noise_out: torch.Tensor | None = None  # f(eps_out) [K, 1, out]

    @property
    def noise_size(self) -> int:
        return self.weight.shape[1] + self.weight.shape[2]

    @torch.no_grad()
    def reset_parameters(self, generators: Sequence[torch.Generator]) -> None:
        fan_in = self.weight.shape[1]
        bound = 1.0 / math.sqrt(fan_in)
        for k, gen in enumerate(generators):
            self.weight[k].copy_(torch.empty(self.weight.shape[1:]).uniform_(-bound, bound, generator=gen))
            self.bias[k].copy_(torch.empty(self.bias.shape[1:]).uniform_(-bound, bound, generator=gen))
        self.weight_sigma.fill_(self.sigma0 / math.sqrt(fan_in))
        self.bias_sigma.fill_(self.sigma0 / math.sqrt(fan_in))

    def set_noise(self, eps: torch.Tensor | None) -> None:
        """eps ``[K, in + out]`` standard normal draws (None: no noise)."""
        if eps is None:
            self.noise_in = self.noise_out = None
            return
        noise = _signed_sqrt(eps.to(self.weight.device))
        fan_in = self.weight.shape[1]
        self.noise_in, self.noise_out = noise[:, :fan_in, None], noise[:, None, fan_in:]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.noise_in is None or self.noise_out is None:
            return torch.baddbmm(self.bias, x, self.weight)
        bias = self.bias + self.bias_sigma * self.noise_out
        if x.shape[1] < NOISY_ROWS_FOR_WEIGHTS:
            # a few rows (acting): x (W_mu + W_sigma * e_in e_out) = x W_mu + ((x * e_in) W_sigma) * e_out,
            # without forming the [K, in, out] noisy weights
            noisy = torch.bmm(x * self.noise_in.transpose(1, 2), self.weight_sigma) * self.noise_out
            return torch.baddbmm(bias, x, self.weight) + noisy
        # a minibatch: forming the noisy weights (in x out per agent) costs less than a second product
        weight = torch.addcmul(self.weight, self.weight_sigma, self.noise_in * self.noise_out)
        return torch.baddbmm(bias, x, weight)


LAYER_NORM_EPS = 1e-5  # torch's default (nn.LayerNorm); flax's nn.LayerNorm, which PQN uses, has 1e-6


class StackedLayerNorm(nn.Module):
    """K independent layer norms (Ba et al. 2016) over the last axis: ``y[k] = (x[k] - mean) /
    sqrt(var + eps) * weight[k] + bias[k]``, mean and biased variance over each row's ``features``
    values. The normalisation itself has no parameters and works row by row, so one
    ``nn.functional.layer_norm`` (without affine) serves all K agents; each agent's elementwise affine
    follows as a product and a sum (not ``addcmul``: two correctly rounded ops give every element the
    same result wherever a kernel's vector body or scalar tail meets it)."""

    def __init__(self, num_agents: int, features: int, eps: float = LAYER_NORM_EPS) -> None:
        super().__init__()
        self.eps = float(eps)
        self.weight = nn.Parameter(torch.empty(num_agents, 1, features))
        self.bias = nn.Parameter(torch.empty(num_agents, 1, features))

    @torch.no_grad()
    def reset_parameters(self, generators: Sequence[torch.Generator]) -> None:
        # nn.LayerNorm's init (weight 1, bias 0): nothing drawn, so the other layers' initial weights
        # are those of the network without layer norm
        del generators
        self.weight.fill_(1.0)
        self.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``[K, M, features]``: row ``x[k, m]`` normalised with agent k's affine."""
        normed = nn.functional.layer_norm(x, x.shape[-1:], eps=self.eps)
        return torch.mul(normed, self.weight).add_(self.bias)

    def channels(self, x: torch.Tensor, agent: int) -> torch.Tensor:
        """Agent ``agent``'s conv output ``x`` ``[B, C, H, W]`` normalised over the channels at each
        position (flax's nn.LayerNorm on NHWC, as PQN's conv torso); a channels-last ``x`` needs no copy."""
        normed = nn.functional.layer_norm(x.permute(0, 2, 3, 1), x.shape[1:2], eps=self.eps)
        return torch.mul(normed, self.weight[agent]).add_(self.bias[agent]).permute(0, 3, 1, 2)


def _layer_norm_or_none(layer_norm: bool, num_agents: int, features: int) -> StackedLayerNorm | None:
    return StackedLayerNorm(num_agents, features) if layer_norm else None


def linear_layer(
    num_agents: int, in_features: int, out_features: int, noisy: bool, sigma0: float
) -> StackedLinear | StackedNoisyLinear:
    if noisy:
        return StackedNoisyLinear(num_agents, in_features, out_features, sigma0)
    return StackedLinear(num_agents, in_features, out_features)


class StackedConv2d(nn.Module):
    """K independent 2-D convolutions: agent k's filters ``weight[k]`` see agent k's images alone."""

    def __init__(
        self, num_agents: int, in_channels: int, out_channels: int, kernel: int, stride: int
    ) -> None:
        super().__init__()
        self.stride = stride
        self.weight = nn.Parameter(torch.empty(num_agents, out_channels, in_channels, kernel, kernel))
        self.bias = nn.Parameter(torch.empty(num_agents, out_channels))

    @torch.no_grad()
    def reset_parameters(self, generators: Sequence[torch.Generator]) -> None:
        # nn.Conv2d's default init (bound 1/sqrt(fan_in) for weight and bias), per agent as above.
        bound = 1.0 / math.sqrt(math.prod(self.weight.shape[2:]))
        for k, gen in enumerate(generators):
            self.weight[k].copy_(torch.empty(self.weight.shape[1:]).uniform_(-bound, bound, generator=gen))
            self.bias[k].copy_(torch.empty(self.bias.shape[1:]).uniform_(-bound, bound, generator=gen))

    def forward(self, x: torch.Tensor, agent: int) -> torch.Tensor:
        """Agent ``agent``'s convolution of ``x`` ``[B, C, H, W]``. Channels-last (NHWC) tensors take
        oneDNN's faster kernels on the CPU; one call per agent beats a grouped convolution over all K
        (both measured in docs/performance.md)."""
        weight = self.weight[agent].contiguous(memory_format=torch.channels_last)
        return nn.functional.conv2d(x, weight, self.bias[agent], self.stride)


ROW_ALIGN = 64  # floats: a multiple of every CPU vector width and unroll factor torch uses


def flatten_parameters(module: nn.Module) -> nn.Parameter:
    """Move every parameter of ``module`` (and its gradient) into one ``[K, N]`` tensor; returns it.

    The layers' parameters become views of it, so the module computes as before, while the optimiser,
    gradient clipping and target updates make one call per step instead of one per tensor. They are
    element-wise, so the results do not change. Call it once, after ``.to(device)`` and after any copy.
    """
    params = list(module.parameters())
    num_agents = params[0].shape[0]
    values = torch.cat([p.detach().reshape(num_agents, -1) for p in params], 1)
    # Each row padded with zeros to a multiple of ROW_ALIGN floats: vectorised kernels then treat
    # every agent's elements alike whatever K is. (Fused AdamW's scalar tail rounds its weight decay
    # differently from its vector body, which made an agent's weights depend on K.) The padding has
    # zero gradient and stays zero.
    width = -(-values.shape[1] // ROW_ALIGN) * ROW_ALIGN
    padded = torch.zeros(num_agents, width, dtype=values.dtype, device=values.device)
    padded[:, : values.shape[1]] = values
    flat = nn.Parameter(padded, params[0].requires_grad)
    if flat.requires_grad:
        flat.grad = torch.zeros_like(flat)
    _bind_views(module, flat)
    return flat


def _bind_views(module: nn.Module, flat: nn.Parameter) -> None:
    offset = 0
    for p in module.parameters():
        shape = (flat.shape[0], *p.shape[1:])
        n = math.prod(shape[1:])
        p.grad = None
        p.data = flat.data[:, offset : offset + n].view(shape)
        if flat.grad is not None:
            p.grad = flat.grad[:, offset : offset + n].view(shape)
        offset += n


@torch.no_grad()
def select_agents_(module: nn.Module, flat: nn.Parameter, index: torch.Tensor) -> None:
    """Keep the agents at positions ``index`` of a flattened module, in that order, and drop the rest."""
    grad = flat.grad
    flat.grad = None
    flat.data = flat.data.index_select(0, index)
    if grad is not None:
        flat.grad = grad.index_select(0, index)
    _bind_views(module, flat)


def _reset_all(module: nn.Module, init_generators: Sequence[torch.Generator] | None, num_agents: int) -> None:
    """Initialise every stacked layer, in registration order, from each agent's own generator."""
    gens = _generators(num_agents, init_generators)
    for layer in module.modules():
        if isinstance(layer, (StackedLinear, StackedNoisyLinear, StackedConv2d, StackedLayerNorm)):
            layer.reset_parameters(gens)


def noisy_layers(module: nn.Module) -> list[StackedNoisyLinear]:
    return [layer for layer in module.modules() if isinstance(layer, StackedNoisyLinear)]


@torch.no_grad()
def sample_noise(module: nn.Module, generators: Sequence[torch.Generator]) -> None:
    """New factorised noise for every noisy layer: agent k's from ``generators[k]`` alone (one draw per
    agent for all layers, in registration order), so an agent's noise does not depend on K."""
    layers = noisy_layers(module)
    sizes = [layer.noise_size for layer in layers]
    eps = torch.stack([torch.randn(sum(sizes), generator=gen) for gen in generators])  # [K, total]
    for layer, part in zip(layers, eps.split(sizes, dim=1), strict=True):
        layer.set_noise(part)


def clear_noise(module: nn.Module) -> None:
    """Every noisy layer computes with its mean weights (no noise)."""
    for layer in noisy_layers(module):
        layer.set_noise(None)


def _generators(num_agents: int, init_generators: Sequence[torch.Generator] | None) -> list[torch.Generator]:
    if init_generators is None:
        return [torch.default_generator] * num_agents
    gens = list(init_generators)
    if len(gens) != num_agents:
        raise ValueError(f"got {len(gens)} init generators for {num_agents} agents")
    return gens


def _add_tau_embedding(
    network: nn.Module, num_agents: int, dim: int, features: int, noisy: bool, sigma0: float
) -> None:
    """IQN's layer phi: cos(pi i tau), i = 0..dim-1 -> the torso's width (registered last, so the other
    layers' initial weights are those of the network without it)."""
    if int(dim) < 0:
        raise ValueError(f"tau_embedding_dim ({dim}) must be >= 1 (0: no embedding)")
    setattr(network, "tau_embedding_dim", int(dim))  # noqa: B010 (an int attribute of a Module)
    if dim:
        network.tau_embedding = linear_layer(num_agents, int(dim), features, noisy, sigma0)


def quantile_values(
    network: nn.Module, obs: torch.Tensor, taus: torch.Tensor, features: torch.Tensor | None = None
) -> torch.Tensor:
    """IQN's Z_tau(s, a) (Dabney et al. 2018b eq. 4): obs ``[K, B, *obs_shape]``, taus ``[K, B, T]``
    -> ``[K, B, n_actions, T]``. The torso's features psi(s) are multiplied element-wise by the
    embedding phi(tau) = ReLU(sum_i cos(pi i tau) w_i + b), i = 0..n-1, then the head maps each.
    ``features``: psi(obs) of this network if already computed (the torso then does not run again)."""
    k, b, t = taus.shape
    net: Any = network  # an MLP or ConvQNetwork built with tau_embedding_dim
    if features is None:
        features = net.features(obs)  # [K, B, D]
    i = torch.arange(net.tau_embedding_dim, device=taus.device, dtype=taus.dtype)
    cosines = torch.cos(math.pi * i * taus.unsqueeze(-1)).reshape(k, b * t, -1)  # [K, B*T, n]
    phi = torch.relu(net.tau_embedding(cosines)).view(k, b, t, -1)
    out = net.head_forward((features.unsqueeze(2) * phi).view(k, b * t, -1))  # [K, B*T, A]
    return out.view(k, b, t, -1).transpose(2, 3)


class DuelingHead(nn.Module):
    """Dueling streams (Wang et al. 2016, "Dueling Network Architectures for Deep RL"): a state-value
    stream V(s) and an advantage stream A(s, a), one hidden layer of ``width`` each, combined as
    Q = V + (A - mean_a A), the paper's identifiable form; with ``atoms`` > 1, per atom (Rainbow).
    ``layer_norm``: each stream's hidden layer normalised before its activation."""

    def __init__(
        self,
        num_agents: int,
        in_features: int,
        width: int,
        n_actions: int,
        activation: Callable[[torch.Tensor], torch.Tensor],
        atoms: int = 1,
        noisy: bool = False,
        sigma0: float = 0.5,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.activation, self.n_actions, self.atoms = activation, n_actions, atoms
        self.value_hidden = linear_layer(num_agents, in_features, width, noisy, sigma0)
        self.value_out = linear_layer(num_agents, width, atoms, noisy, sigma0)
        self.advantage_hidden = linear_layer(num_agents, in_features, width, noisy, sigma0)
        self.advantage_out = linear_layer(num_agents, width, n_actions * atoms, noisy, sigma0)
        # registered after the linear layers (None: not registered, the module as without layer norm)
        self.value_norm = _layer_norm_or_none(layer_norm, num_agents, width)
        self.advantage_norm = _layer_norm_or_none(layer_norm, num_agents, width)

    def _hidden(self, layer: nn.Module, norm: StackedLayerNorm | None, x: torch.Tensor) -> torch.Tensor:
        h = layer(x)
        return self.activation(h if norm is None else norm(h))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.value_out(self._hidden(self.value_hidden, self.value_norm, x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        advantage = self.advantage_out(self._hidden(self.advantage_hidden, self.advantage_norm, x))
        if self.atoms == 1:
            return self.value(x) + advantage - advantage.mean(dim=-1, keepdim=True)
        advantage = advantage.unflatten(-1, (self.n_actions, self.atoms))  # [..., A, atoms]
        return self.value(x).unsqueeze(-2) + advantage - advantage.mean(dim=-2, keepdim=True)


@register("network")
class MLP(nn.Module):
    """Fully connected Q-network: obs -> hidden_sizes (activation) -> n_actions.

    ``dueling=True`` splits the last hidden layer into the value and advantage streams of the dueling
    architecture (Wang et al. 2016), each as wide as that layer. ``noisy=True`` makes every layer a
    noisy one (Fortunato et al. 2018) with ``sigma0``; ``atoms`` > 1 (set by distributional learners)
    gives ``[..., n_actions, atoms]`` outputs. ``layer_norm=True``: every hidden layer is linear ->
    LayerNorm -> activation (PQN's Dense -> LayerNorm -> ReLU), the dueling streams' too.
    """

    head: nn.Module

    def __init__(
        self,
        obs_shape: Sequence[int],
        n_actions: int,
        num_agents: int = 1,
        init_generators: Sequence[torch.Generator] | None = None,
        hidden_sizes: Sequence[int] = (128, 128),
        activation: str = "relu",
        dueling: bool = False,
        noisy: bool = False,
        sigma0: float = 0.5,
        atoms: int = 1,
        tau_embedding_dim: int = 0,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.obs_dims = len(obs_shape)
        self.activation_name = activation
        self.activation = _activation(activation)
        self.dueling, self.noisy, self.layer_norm = bool(dueling), bool(noisy), bool(layer_norm)
        self.n_actions, self.atoms = n_actions, _check_atoms(atoms)
        widths = [math.prod(obs_shape), *_check_sizes(hidden_sizes)]
        if self.dueling:  # the last hidden layer becomes the two streams
            widths, stream_width = widths[:-1], widths[-1]
        trunk = [
            linear_layer(num_agents, i, o, noisy, sigma0)
            for i, o in zip(widths[:-1], widths[1:], strict=True)
        ]
        self.hidden = nn.ModuleList(trunk)
        self.trunk = trunk  # the same layers, typed, for the hot loops below
        norms = [StackedLayerNorm(num_agents, o) for o in widths[1:]] if self.layer_norm else []
        if norms:  # registered only with layer norm: without it, the module as it always was
            self.hidden_norms = nn.ModuleList(norms)
        self.trunk_norms = norms  # the same, typed; one per trunk layer, or none
        if self.dueling:
            self.head = DuelingHead(
                num_agents,
                widths[-1],
                stream_width,
                n_actions,
                self.activation,
                self.atoms,
                noisy,
                sigma0,
                self.layer_norm,
            )
        else:
            self.head = linear_layer(num_agents, widths[-1], n_actions * self.atoms, noisy, sigma0)
        _add_tau_embedding(self, num_agents, tau_embedding_dim, widths[-1], noisy, sigma0)
        _reset_all(self, init_generators, num_agents)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.flatten(start_dim=obs.dim() - self.obs_dims).float()
        activation, norms = _torso_activation(self.activation_name), self.trunk_norms
        for j, layer in enumerate(self.trunk):  # a plain layer(x) minus Module.__call__
            x = layer(x) if self.noisy else torch.baddbmm(layer.bias, x, layer.weight)
            x = activation(norms[j](x) if norms else x)
        return x

    def head_forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features ``[K, M, D]`` -> ``[K, M, n_actions]`` (or ``[K, M, n_actions, atoms]``)."""
        if isinstance(self.head, StackedLinear):
            out = torch.baddbmm(self.head.bias, x, self.head.weight)
        else:
            out = self.head(x)
        out = out.float()  # bfloat16 under precision=bf16's autocast; the losses work in float32
        if self.atoms > 1 and not self.dueling:
            return out.unflatten(-1, (self.n_actions, self.atoms))
        return out

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head_forward(self.features(obs))


@register("network")
class ConvQNetwork(nn.Module):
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
        activation: str = "relu",
        input_scale: float = 1.0,
        channels_last: bool = False,
        dueling: bool = False,
        noisy: bool = False,
        sigma0: float = 0.5,
        atoms: int = 1,
        tau_embedding_dim: int = 0,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        if len(obs_shape) != 3:
            raise ValueError(
                f"obs_shape ({tuple(obs_shape)}) is not an image; a ConvQNetwork needs [C, H, W] "
                "(or [H, W, C] with channels_last) observations, e.g. an Atari or MinAtar env"
            )
        if not conv_layers or any(len(layer) != 3 or min(layer) < 1 for layer in conv_layers):
            raise ValueError(f"conv_layers ({conv_layers}) must list [out_channels, kernel, stride] >= 1")
        _check_sizes([hidden_size], "hidden_size")
        self.activation, self.activation_name = _activation(activation), activation
        self.input_scale, self.channels_last = float(input_scale), channels_last
        channels, height, width = (obs_shape[2], *obs_shape[:2]) if channels_last else obs_shape
        convs = []
        for out_channels, kernel, stride in conv_layers:
            convs.append(StackedConv2d(num_agents, channels, out_channels, kernel, stride))
            channels, height, width = (
                out_channels,
                (height - kernel) // stride + 1,
                (width - kernel) // stride + 1,
            )
            if height < 1 or width < 1:
                raise ValueError(
                    f"conv_layers ({conv_layers}) shrink obs_shape {tuple(obs_shape)} to nothing"
                )
        self.convs = nn.ModuleList(convs)
        self.layer_norm = bool(layer_norm)
        norms = [StackedLayerNorm(num_agents, conv.weight.shape[1]) for conv in convs] if layer_norm else []
        if norms:  # registered only with layer norm: without it, the module as it always was
            self.conv_norms = nn.ModuleList(norms)
        self.torso_norms = norms  # the same, typed; one per conv layer, or none
        features = channels * height * width
        self.dueling, self.n_actions, self.atoms = bool(dueling), n_actions, _check_atoms(atoms)
        self.head: nn.Module
        self.hidden_norm: StackedLayerNorm | None = None
        if self.dueling:
            self.head = DuelingHead(
                num_agents,
                features,
                hidden_size,
                n_actions,
                self.activation,
                self.atoms,
                noisy,
                sigma0,
                self.layer_norm,
            )
        else:
            self.hidden = linear_layer(num_agents, features, hidden_size, noisy, sigma0)
            self.head = linear_layer(num_agents, hidden_size, n_actions * self.atoms, noisy, sigma0)
            self.hidden_norm = _layer_norm_or_none(self.layer_norm, num_agents, hidden_size)
        _add_tau_embedding(self, num_agents, tau_embedding_dim, features, noisy, sigma0)
        _reset_all(self, init_generators, num_agents)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        k, lead = obs.shape[0], obs.shape[1:-3]  # [K, B..., *obs_shape]
        out = self.head_forward(self.features(obs.reshape(k, -1, *obs.shape[-3:])))
        return out.reshape(k, *lead, *out.shape[2:])

    def head_forward(self, x: torch.Tensor) -> torch.Tensor:
        """Conv features ``[K, M, D]`` -> ``[K, M, n_actions]`` (or ``[K, M, n_actions, atoms]``)."""
        if not self.dueling:
            x = self.hidden(x)
            x = self.activation(x if self.hidden_norm is None else self.hidden_norm(x))
        out = self.head(x).float()  # bfloat16 under precision=bf16's autocast
        if self.atoms > 1 and not self.dueling:
            return out.unflatten(-1, (self.n_actions, self.atoms))
        return out

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations ``[K, B, *obs_shape]`` -> flattened conv features ``[K, B, D]``."""
        k = obs.shape[0]
        x = obs.float()
        if self.input_scale != 1.0:
            x = x * self.input_scale
        if self.channels_last:
            x = x.permute(0, 1, 4, 2, 3)
        features, activation, norms = [], _torso_activation(self.activation_name), self.torso_norms
        for agent in range(k):
            h = x[agent].contiguous(memory_format=torch.channels_last)
            for j, conv in enumerate(self.convs):
                h = conv(h, agent)
                h = activation(norms[j].channels(h, agent) if norms else h)
            features.append(h.flatten(1))  # [B, C * H * W] in (C, H, W) order, whatever the memory layout
        return torch.stack(features)  # [K, B, features]


declare_interface("network", nn.Module)
