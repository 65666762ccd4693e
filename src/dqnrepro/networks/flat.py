"""A population's parameters as one tensor: every parameter of a network (and its gradient) moved into
one ``[K, N]`` tensor whose rows are the agents, so the optimiser, gradient clipping and target updates
make one call per step instead of one per tensor.

Interface: ``flatten_parameters(module) -> [K, N]`` (the layers' parameters become views of it);
``select_agents_(module, flat, index)`` keeps the agents at ``index``, in that order.
"""

from __future__ import annotations

import math

import torch
from torch import nn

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
