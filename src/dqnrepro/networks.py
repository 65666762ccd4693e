"""Q-networks for a population of K agents.

Interface: an ``nn.Module`` built as ``Network(obs_shape, n_actions, num_agents, init_generators)``,
mapping observations ``[K, B, *obs_shape]`` to Q-values ``[K, B, n_actions]``. Every weight carries a
leading agent axis, so one batched matrix product (``baddbmm``) serves all K agents while their
parameters, and therefore their gradients, stay separate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from torch import nn

ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "relu": torch.relu,
    "tanh": torch.tanh,
    "elu": nn.functional.elu,
    "gelu": nn.functional.gelu,
    "silu": nn.functional.silu,
}


def _activation(name: str) -> Callable[[torch.Tensor], torch.Tensor]:
    if name not in ACTIVATIONS:
        raise ValueError(f"activation ({name!r}) is not one of {sorted(ACTIVATIONS)}")
    return ACTIVATIONS[name]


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


def _generators(num_agents: int, init_generators: Sequence[torch.Generator] | None) -> list[torch.Generator]:
    if init_generators is None:
        return [torch.default_generator] * num_agents
    gens = list(init_generators)
    if len(gens) != num_agents:
        raise ValueError(f"got {len(gens)} init generators for {num_agents} agents")
    return gens


class MLP(nn.Module):
    """Fully connected Q-network: obs -> hidden_sizes (activation) -> n_actions."""

    def __init__(
        self,
        obs_shape: Sequence[int],
        n_actions: int,
        num_agents: int = 1,
        init_generators: Sequence[torch.Generator] | None = None,
        hidden_sizes: Sequence[int] = (128, 128),
        activation: str = "relu",
    ) -> None:
        super().__init__()
        self.obs_dims = len(obs_shape)
        self.activation = _activation(activation)
        widths = [math.prod(obs_shape), *_check_sizes(hidden_sizes)]
        self.hidden = nn.ModuleList(
            StackedLinear(num_agents, i, o) for i, o in zip(widths[:-1], widths[1:], strict=True)
        )
        self.build_head(num_agents, widths[-1], n_actions)
        gens = _generators(num_agents, init_generators)
        for layer in self.modules():  # registration order: trunk first, then the head(s)
            if isinstance(layer, StackedLinear):
                layer.reset_parameters(gens)

    def build_head(self, num_agents: int, width: int, n_actions: int) -> None:
        self.head = StackedLinear(num_agents, width, n_actions)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.flatten(start_dim=obs.dim() - self.obs_dims).float()
        for layer in self.hidden:
            x = self.activation(layer(x))
        return x

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(obs))


class DuelingMLP(MLP):
    """Dueling architecture (Wang et al. 2016, "Dueling Network Architectures for Deep RL").

    A shared trunk feeds a state-value stream V(s) and an advantage stream A(s, a), each with one
    hidden layer of ``stream_size``; Q = V + (A - mean_a A), the paper's identifiable form.
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        n_actions: int,
        num_agents: int = 1,
        init_generators: Sequence[torch.Generator] | None = None,
        hidden_sizes: Sequence[int] = (128,),
        stream_size: int = 128,
        activation: str = "relu",
    ) -> None:
        if stream_size < 1:
            raise ValueError(f"stream_size ({stream_size}) must be a positive layer width")
        self._stream_size = int(stream_size)
        super().__init__(obs_shape, n_actions, num_agents, init_generators, hidden_sizes, activation)

    def build_head(self, num_agents: int, width: int, n_actions: int) -> None:
        self.value_hidden = StackedLinear(num_agents, width, self._stream_size)
        self.value_out = StackedLinear(num_agents, self._stream_size, 1)
        self.advantage_hidden = StackedLinear(num_agents, width, self._stream_size)
        self.advantage_out = StackedLinear(num_agents, self._stream_size, n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.features(obs)
        value = self.value_out(self.activation(self.value_hidden(x)))
        advantage = self.advantage_out(self.activation(self.advantage_hidden(x)))
        return value + advantage - advantage.mean(dim=-1, keepdim=True)
