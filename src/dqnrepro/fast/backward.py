"""A fast path: DQN's update on a plain MLP with its backward pass written by hand.

For networks this small, autograd's per-op bookkeeping costs more than the arithmetic, so where the
network is a plain ``networks.MLP`` (no dueling streams, no noise, one output per action, an activation
in ``DERIVATIVES``) and the loss offers ``value_and_grad``, ``td_loss_and_grads`` computes
``learners.dqn.td_loss`` and writes its gradient into the parameters' ``.grad`` with the same kernels
autograd would call. It matches autograd of ``td_loss`` to ~1e-5 (tests/test_fast_paths.py), not bit
for bit (the kernels' summation order differs), so ``fast_paths=false`` (autograd) trains a slightly
different run; docs/performance.md has what it saves.

Interface: ``supports(network, loss)``; ``td_loss_and_grads(network, obs, action, target, loss,
weights, dtype) -> (loss [K], Q(s, a) [K, B])``, both detached; ``forward_with_activations`` and
``backward_into_grads`` are its two halves.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
from torch import nn

from dqnrepro.losses import Loss
from dqnrepro.networks import IN_PLACE, MLP, StackedLinear

# grad * d activation(x) / dx in terms of the activation's output y, for the hand-written backward:
# the kernels autograd itself calls, written over ``grad`` (always a temporary there).
DERIVATIVES: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "relu": lambda grad, y: torch.ops.aten.threshold_backward.grad_input(grad, y, 0, grad_input=grad),
    "tanh": lambda grad, y: torch.ops.aten.tanh_backward.grad_input(grad, y, grad_input=grad),
}


class Activations(NamedTuple):
    """What ``forward_with_activations`` keeps for the hand-written backward pass."""

    inputs: list[torch.Tensor]  # each layer's input, the observations first
    weights: list[torch.Tensor]  # each layer's weight as the products used it (a bf16 copy or itself)


def supports(network: nn.Module, loss: Loss) -> bool:
    """The network is a plain MLP (no layer norm either) and the loss knows its own derivative."""
    if not isinstance(network, MLP) or not hasattr(loss, "value_and_grad"):
        return False
    plain = not (network.dueling or network.noisy or network.layer_norm) and network.atoms == 1
    return plain and network.activation_name in DERIVATIVES


@torch.no_grad()
def td_loss_and_grads(
    network: MLP,
    obs: torch.Tensor,
    action: torch.Tensor,
    target: torch.Tensor,
    loss: Loss,
    weights: torch.Tensor | None,
    dtype: torch.dtype = torch.float32,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``learners.dqn.td_loss`` of the network's Q(s, a) (its value per agent ``[K]``, and Q(s, a)
    ``[K, B]``), with d loss / d parameters written into each parameter's ``.grad``: d loss / d Q(s, a)
    = w_b * loss'(Q(s_b, a_b) - y_b) / B on the action taken, 0 on the others, then back through the
    layers."""
    index = action.unsqueeze(-1)
    q, saved = forward_with_activations(network, obs, dtype)
    q_tm1 = q.gather(-1, index).squeeze(-1)  # [K, B]
    value, grad = loss.value_and_grad(q_tm1, target)
    if weights is not None:
        value, grad = value * weights, grad * weights
    grad_q = torch.zeros_like(q).scatter_(-1, index, grad.div_(q_tm1.shape[-1]).unsqueeze(-1))
    backward_into_grads(network, saved, grad_q)
    return value.mean(dim=-1), q_tm1


@torch.no_grad()
def forward_with_activations(
    network: MLP, obs: torch.Tensor, dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, Activations]:
    """Q-values (float32) and what the backward pass needs: each layer's input and weights.
    ``dtype`` bfloat16 (``precision=bf16``): the products in bfloat16, on one bfloat16 copy of each
    weight made here and used again by the backward pass."""
    x = obs.flatten(start_dim=obs.dim() - network.obs_dims).float().to(dtype)
    head = network.head
    assert isinstance(head, StackedLinear)
    layers = [*network.trunk, head]
    weights = [layer.weight.to(dtype) for layer in layers]  # the parameters themselves in fp32
    inputs = [x]
    activation = IN_PLACE.get(network.activation_name, network.activation)
    for layer, weight in zip(network.trunk, weights[:-1], strict=True):
        x = activation(torch.baddbmm(layer.bias.to(dtype), x, weight))
        inputs.append(x)
    q = torch.baddbmm(head.bias.to(dtype), x, weights[-1])
    return q.float(), Activations(inputs, weights)


@torch.no_grad()
def backward_into_grads(network: MLP, saved: Activations, grad_q: torch.Tensor) -> None:
    """Write d loss / d parameter into each parameter's ``.grad`` (allocated by flatten_parameters);
    in bfloat16 if the forward pass was, each gradient then written to its float32 ``.grad``."""
    derivative = DERIVATIVES[network.activation_name]
    assert isinstance(network.head, StackedLinear)
    layers = [*network.trunk, network.head]
    inputs, weights = saved
    low = weights[0].dtype != torch.float32
    grad = grad_q.to(weights[0].dtype)
    for j in reversed(range(len(layers))):
        layer = layers[j]
        assert layer.weight.grad is not None and layer.bias.grad is not None
        if low:  # bf16 products (fp32 accumulation inside), each written to its fp32 gradient
            layer.weight.grad.copy_(torch.bmm(inputs[j].transpose(1, 2), grad))
            layer.bias.grad.copy_(torch.sum(grad, dim=1, keepdim=True))  # as autograd under autocast
        else:
            torch.bmm(inputs[j].transpose(1, 2), grad, out=layer.weight.grad)
            torch.sum(grad, dim=1, keepdim=True, out=layer.bias.grad)
        if j:  # the observations need no gradient
            grad = derivative(torch.bmm(grad, weights[j].transpose(1, 2)), inputs[j])
