"""Heads: what a Q-network makes of its torso's features, for K agents at once.

Interface:
- ``Head`` (a Protocol): ``head(x [K, M, D]) -> [K, M, n_actions]``, or ``[K, M, n_actions, atoms]``
  with ``atoms`` > 1 (a distributional learner's atoms or quantiles); ``layers()``: its layers by the
  names the network registers them under, in registration order (those names are the state_dict keys
  of checkpoints and policy files, so a head keeps the names it was first written with);
- ``QHead``: an optional hidden layer, then one output per action (per action and atom);
- ``DuelingHead``: the value and advantage streams of the dueling architecture, combined per atom;
- ``head_of(kind, in_features, hidden, n_actions, atoms, dueling)``: the head those settings ask for.
A new head is one class with ``layers`` and a call, chosen in ``head_of``.
"""

from __future__ import annotations

from typing import Protocol

import torch
from torch import nn

from dqnrepro.networks.stacked import LayerKind, StackedLayerNorm, StackedLinear, activation_of


class Head(Protocol):
    def __call__(self, x: torch.Tensor) -> torch.Tensor: ...

    def layers(self) -> dict[str, nn.Module]: ...


def per_atom(out: torch.Tensor, n_actions: int, atoms: int) -> torch.Tensor:
    """``[..., n_actions * atoms]`` -> ``[..., n_actions, atoms]`` (a view); with one atom, as it is."""
    return out if atoms == 1 else out.unflatten(-1, (n_actions, atoms))


class QHead:
    """Q-values from features: with ``hidden``, a hidden layer of that width first (linear, its layer
    norm with ``kind.layer_norm``, the activation), then a linear map to one value per action and atom.
    Its layers are the network's own (``hidden``, ``head``, ``hidden_norm``), as the MLP's output layer
    and the conv network's fc layer were before heads were written apart."""

    def __init__(
        self, kind: LayerKind, in_features: int, hidden: int | None, n_actions: int, atoms: int
    ) -> None:
        self.activation, self.n_actions, self.atoms = activation_of(kind.activation), n_actions, atoms
        self.hidden = kind.linear(in_features, hidden) if hidden else None
        self.out = kind.linear(hidden or in_features, n_actions * atoms)
        self.hidden_norm = kind.norm(hidden) if hidden else None

    def layers(self) -> dict[str, nn.Module]:
        named = {"hidden": self.hidden, "head": self.out, "hidden_norm": self.hidden_norm}
        return {name: layer for name, layer in named.items() if layer is not None}

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if self.hidden is not None:
            h = self.hidden(x)
            x = self.activation(h if self.hidden_norm is None else self.hidden_norm(h))
        if isinstance(self.out, StackedLinear):  # the layer's own product, minus Module.__call__
            out = torch.baddbmm(self.out.bias, x, self.out.weight)
        else:
            out = self.out(x)
        return out if self.atoms == 1 else per_atom(out, self.n_actions, self.atoms)


class DuelingHead(nn.Module):
    """Dueling streams (Wang et al. 2016, "Dueling Network Architectures for Deep RL"): a state-value
    stream V(s) and an advantage stream A(s, a), one hidden layer of ``width`` each, combined as
    Q = V + (A - mean_a A), the paper's identifiable form; with ``atoms`` > 1, per atom (Rainbow).
    With ``kind.layer_norm``, each stream's hidden layer normalised before its activation. One module,
    registered as the network's ``head``."""

    def __init__(self, kind: LayerKind, in_features: int, width: int, n_actions: int, atoms: int = 1) -> None:
        super().__init__()
        self.activation, self.n_actions, self.atoms = activation_of(kind.activation), n_actions, atoms
        self.value_hidden = kind.linear(in_features, width)
        self.value_out = kind.linear(width, atoms)
        self.advantage_hidden = kind.linear(in_features, width)
        self.advantage_out = kind.linear(width, n_actions * atoms)
        # registered after the linear layers (None: not registered, the module as without layer norm)
        self.value_norm = kind.norm(width)
        self.advantage_norm = kind.norm(width)

    def layers(self) -> dict[str, nn.Module]:
        return {"head": self}

    def _hidden(self, layer: nn.Module, norm: StackedLayerNorm | None, x: torch.Tensor) -> torch.Tensor:
        h = layer(x)
        return self.activation(h if norm is None else norm(h))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        return self.value_out(self._hidden(self.value_hidden, self.value_norm, x))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        advantage = self.advantage_out(self._hidden(self.advantage_hidden, self.advantage_norm, x))
        if self.atoms == 1:
            return self.value(x) + advantage - advantage.mean(dim=-1, keepdim=True)
        advantage = per_atom(advantage, self.n_actions, self.atoms)  # [..., A, atoms]
        return self.value(x).unsqueeze(-2) + advantage - advantage.mean(dim=-2, keepdim=True)


def head_of(
    kind: LayerKind, in_features: int, hidden: int | None, n_actions: int, atoms: int, dueling: bool
) -> Head:
    """The head of a network whose torso gives ``in_features``: the dueling streams (each ``hidden``
    wide) or a Q head (its hidden layer ``hidden`` wide, None: none)."""
    if not dueling:
        return QHead(kind, in_features, hidden, n_actions, atoms)
    if not hidden:
        raise ValueError("dueling streams need a hidden width (the torso gives none)")
    return DuelingHead(kind, in_features, hidden, n_actions, atoms)
