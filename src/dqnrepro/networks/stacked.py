"""The layers of K agents at once: every weight carries a leading agent axis, so one batched product
(``baddbmm``) serves all K agents while their parameters, and therefore their gradients, stay separate;
each agent's initial weights and noise are drawn from that agent's own generator, so they do not depend
on K.

Interface:
- ``StackedLinear``, ``StackedNoisyLinear`` (Fortunato et al. 2018's factorised noise), ``StackedLayerNorm``
  (Ba et al. 2016), ``StackedConv2d``: each with ``reset_parameters(generators)``, one generator per agent;
- ``LayerKind``: what every layer of one network is (K agents, the activation, noisy or plain linear maps,
  a layer norm after each hidden map or none); ``linear(in, out)`` and ``norm(features)`` make them;
  ``linear_layer`` is its plain-function form;
- ``ACTIVATIONS`` (and ``IN_PLACE``, the same in place), ``activation_of(name)``, ``torso_activation(name)``;
- ``reset_all(module, init_generators, num_agents)``: every stacked layer initialised in registration order;
- ``noisy_layers(module)``, ``sample_noise(module, generators)``, ``clear_noise(module)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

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


def activation_of(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    if name not in ACTIVATIONS:
        raise ValueError(f"activation ({name!r}) is not one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def torso_activation(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    """The activation a torso applies to each layer's fresh output: in place where no autograd graph
    is being built (acting, target values), else out of place."""
    return IN_PLACE[name] if name in IN_PLACE and not torch.is_grad_enabled() else ACTIVATIONS[name]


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


@dataclass(frozen=True)
class LayerKind:
    """What every layer of one network is, torso and head alike: K agents' layers, noisy linear maps
    (with ``sigma0``) or plain ones, a layer norm after each hidden map (``layer_norm``) or none, and the
    hidden layers' ``activation`` (a name of ``ACTIVATIONS``)."""

    num_agents: int
    activation: str = "relu"
    noisy: bool = False
    sigma0: float = 0.5
    layer_norm: bool = False

    def linear(self, in_features: int, out_features: int) -> StackedLinear | StackedNoisyLinear:
        return linear_layer(self.num_agents, in_features, out_features, self.noisy, self.sigma0)

    def norm(self, features: int) -> StackedLayerNorm | None:
        """The layer norm after a hidden map of ``features`` outputs (None without layer norm: nothing
        registered, the module as without it)."""
        return StackedLayerNorm(self.num_agents, features) if self.layer_norm else None


def reset_all(module: nn.Module, init_generators: Sequence[torch.Generator] | None, num_agents: int) -> None:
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
