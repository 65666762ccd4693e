"""Q-networks for a population of K agents, each a torso and a head.

Interface: an ``nn.Module`` built as ``Network(obs_shape, n_actions, num_agents, init_generators)``,
mapping observations ``[K, B, *obs_shape]`` to Q-values ``[K, B, n_actions]``. Every weight carries a
leading agent axis, so one batched matrix product (``baddbmm``) serves all K agents while their
parameters, and therefore their gradients, stay separate. The options (``torsos.py``): ``MLP`` and
``ConvQNetwork``, each a torso over ``QNetwork`` (``qnetwork.py``), whose head (``heads.py``) and
shared flags (``activation``, ``dueling``, ``noisy``, ``sigma0``, ``atoms``, ``tau_embedding_dim``,
``layer_norm``) are written once; a new torso or a new head is one class.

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
The population's storage: ``flatten_parameters`` (one ``[K, N]`` tensor) and ``select_agents_``
(``flat.py``); the K agents' layers themselves: ``stacked.py``.
"""

from __future__ import annotations

from torch import nn

from dqnrepro.networks.flat import ROW_ALIGN, flatten_parameters, select_agents_
from dqnrepro.networks.heads import DuelingHead, Head, QHead
from dqnrepro.networks.qnetwork import QNetwork, quantile_values
from dqnrepro.networks.stacked import (
    ACTIVATIONS,
    IN_PLACE,
    LAYER_NORM_EPS,
    NOISY_ROWS_FOR_WEIGHTS,
    LayerKind,
    StackedConv2d,
    StackedLayerNorm,
    StackedLinear,
    StackedNoisyLinear,
    clear_noise,
    linear_layer,
    noisy_layers,
    sample_noise,
)
from dqnrepro.networks.torsos import MLP, ConvQNetwork
from dqnrepro.registry import declare_interface

__all__ = [
    "ACTIVATIONS",
    "IN_PLACE",
    "LAYER_NORM_EPS",
    "MLP",
    "NOISY_ROWS_FOR_WEIGHTS",
    "ROW_ALIGN",
    "ConvQNetwork",
    "DuelingHead",
    "Head",
    "LayerKind",
    "QHead",
    "QNetwork",
    "StackedConv2d",
    "StackedLayerNorm",
    "StackedLinear",
    "StackedNoisyLinear",
    "clear_noise",
    "flatten_parameters",
    "linear_layer",
    "noisy_layers",
    "quantile_values",
    "sample_noise",
    "select_agents_",
]

declare_interface("network", nn.Module)
