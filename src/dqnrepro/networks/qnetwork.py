"""A Q-network as a torso and a head: the flags every network takes, written once.

Interface:
- ``QNetwork(n_actions, num_agents, *, activation, dueling, noisy, sigma0, atoms, tau_embedding_dim,
  layer_norm)``: the base of every network option. A subclass is a torso: it takes its own settings
  (passing the rest up as ``**head``), registers its layers, implements ``features(obs [K, B, *obs_shape])
  -> [K, B, D]`` and ends its constructor with ``add_head(D, hidden, init_generators)``; the base gives
  ``head_forward(x [K, M, D])``, ``forward(obs)`` and, with ``tau_embedding_dim``, IQN's ``tau_embedding``;
- ``quantile_values(network, obs, taus, features=None)``: IQN's values at sampled fractions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from dqnrepro.networks.heads import Head, head_of
from dqnrepro.networks.stacked import LayerKind, activation_of, reset_all


def check_atoms(atoms: int) -> int:
    if int(atoms) < 1:
        raise ValueError(f"atoms ({atoms}) must be >= 1")
    return int(atoms)


def check_sizes(hidden_sizes: Sequence[int], key: str = "hidden_sizes") -> list[int]:
    sizes = [int(h) for h in hidden_sizes]
    if not sizes or any(h < 1 for h in sizes):
        raise ValueError(f"{key} ({sizes}) must be a non-empty list of positive layer widths")
    return sizes


class QNetwork(nn.Module):
    """Observations -> a torso's features (the subclass) -> a head's Q-values (``heads.head_of``).

    ``activation``: every hidden layer's; ``dueling=True``: the value and advantage streams (Wang et al.
    2016) as the head, each as wide as the hidden width the torso gives it; ``noisy=True``: every linear
    layer a noisy one (Fortunato et al. 2018) with ``sigma0``; ``atoms`` > 1 (set by distributional
    learners): ``[..., n_actions, atoms]`` outputs; ``tau_embedding_dim`` > 0 (set by IQN): the
    ``tau_embedding`` layer between torso and head; ``layer_norm=True``: every hidden layer is linear
    (or conv) -> LayerNorm -> activation (PQN's), the head's hidden layers too.

    The head's layers are registered on the network itself, after the torso's, under the names the head
    gives them (``Head.layers``): the state_dict keys and the order of the initial draws are those of the
    networks before torsos and heads were written apart, so old checkpoints and policy files load.
    """

    head: nn.Module  # the layer registered as ``head``: the output layer, or the dueling streams
    head_part: Head  # the head itself (``add_head``)
    tau_embedding: nn.Module  # with tau_embedding_dim > 0 (``add_head``)

    def __init__(
        self,
        n_actions: int,
        num_agents: int = 1,
        *,
        activation: str = "relu",
        dueling: bool = False,
        noisy: bool = False,
        sigma0: float = 0.5,
        atoms: int = 1,
        tau_embedding_dim: int = 0,
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.activation_name, self.activation = activation, activation_of(activation)
        self.dueling, self.noisy, self.layer_norm = bool(dueling), bool(noisy), bool(layer_norm)
        self.n_actions, self.atoms = n_actions, check_atoms(atoms)
        # sigma0 as given: a noisy layer checks it and says the value as the config spelt it
        self.kind = LayerKind(num_agents, activation, self.noisy, sigma0, self.layer_norm)
        self.tau_embedding_dim = int(tau_embedding_dim)

    def add_head(
        self, features: int, hidden: int | None, init_generators: Sequence[torch.Generator] | None
    ) -> None:
        """The head over the torso's ``features`` (its hidden layer, or each dueling stream, ``hidden``
        wide; None: no hidden layer), its layers registered after the torso's, IQN's tau embedding last;
        then every layer initialised in that order, from each agent's own generator."""
        head = head_of(self.kind, features, hidden, self.n_actions, self.atoms, self.dueling)
        for name, layer in head.layers().items():
            if name in self._modules:
                raise ValueError(f"the head's layer {name!r} has the name of one of the torso's")
            self.add_module(name, layer)
        # held, not registered (its layers are, just above): a head that is itself a module (the
        # dueling streams) would otherwise be registered twice
        object.__setattr__(self, "head_part", head)
        self._add_tau_embedding(features)
        reset_all(self, init_generators, self.kind.num_agents)

    def _add_tau_embedding(self, features: int) -> None:
        """IQN's layer phi: cos(pi i tau), i = 0..dim-1 -> the torso's width (registered last, so the other
        layers' initial weights are those of the network without it)."""
        dim = self.tau_embedding_dim
        if dim < 0:
            raise ValueError(f"tau_embedding_dim ({dim}) must be >= 1 (0: no embedding)")
        if dim:
            self.tau_embedding = self.kind.linear(dim, features)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """Observations ``[K, B, *obs_shape]`` -> the torso's features ``[K, B, D]`` (the subclass's)."""
        raise NotImplementedError

    def head_forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features ``[K, M, D]`` -> ``[K, M, n_actions]`` (or ``[K, M, n_actions, atoms]``)."""
        return self.head_part(
            x
        ).float()  # bfloat16 under precision=bf16's autocast; the losses work in float32

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head_forward(self.features(obs))


def quantile_values(
    network: nn.Module, obs: torch.Tensor, taus: torch.Tensor, features: torch.Tensor | None = None
) -> torch.Tensor:
    """IQN's Z_tau(s, a) (Dabney et al. 2018b eq. 4): obs ``[K, B, *obs_shape]``, taus ``[K, B, T]``
    -> ``[K, B, n_actions, T]``. The torso's features psi(s) are multiplied element-wise by the
    embedding phi(tau) = ReLU(sum_i cos(pi i tau) w_i + b), i = 0..n-1, then the head maps each.
    ``features``: psi(obs) of this network if already computed (the torso then does not run again)."""
    k, b, t = taus.shape
    net: Any = network  # a QNetwork (or any network) built with tau_embedding_dim
    if features is None:
        features = net.features(obs)  # [K, B, D]
    i = torch.arange(net.tau_embedding_dim, device=taus.device, dtype=taus.dtype)
    cosines = torch.cos(math.pi * i * taus.unsqueeze(-1)).reshape(k, b * t, -1)  # [K, B*T, n]
    phi = torch.relu(net.tau_embedding(cosines)).view(k, b, t, -1)
    out = net.head_forward((features.unsqueeze(2) * phi).view(k, b * t, -1))  # [K, B*T, A]
    return out.view(k, b, t, -1).transpose(2, 3)
