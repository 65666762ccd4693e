"""torch.optim's RMSprop (Tieleman & Hinton 2012; centered as Graves 2013) on the one flat tensor, in
place on preallocated buffers: torch's foreach ops in torch's order, its denominator one buffer reused.

Interface:
- ``RMSprop(params, lr=1e-2, alpha=0.99, eps=1e-8, weight_decay=0, momentum=0, centered=False, *,
  maximize, foreach)``: torch.optim.RMSprop's settings and numbers.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch

from dqnrepro.fast.optimizers.flat import FlatOptimizer, check_range
from dqnrepro.registry import register

__all__ = ["RMSprop"]


@register("optimizer", name="dqnrepro.fast.optimizers.RMSprop", aliases=("dqnrepro.optimizers.RMSprop",))
class RMSprop(FlatOptimizer):
    """torch.optim.RMSprop's settings and numbers, in place on preallocated buffers.

    torch has no fused RMSprop; its foreach path over one tensor is the same element-wise ops as these,
    in the same order, but allocates the denominator afresh at every step (1.7M floats for the Nature
    network): here it is one buffer, reused. ``foreach`` is accepted for torch's signature and has no
    effect on one tensor."""

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float = 1e-2,
        alpha: float = 0.99,
        eps: float = 1e-8,
        weight_decay: float = 0,  # torch's defaults, types included: a saved group's repr is theirs
        momentum: float = 0,
        centered: bool = False,
        *,
        maximize: bool = False,
        foreach: bool | None = None,
    ) -> None:
        check_range("lr", lr, 0.0)
        check_range("eps", eps, 0.0)
        check_range("alpha", alpha, 0.0)
        check_range("momentum", momentum, 0.0)
        check_range("weight_decay", weight_decay, 0.0)
        defaults = dict(
            lr=lr,
            momentum=momentum,
            alpha=alpha,
            eps=eps,
            centered=centered,
            weight_decay=weight_decay,
            capturable=False,
            foreach=foreach,
            maximize=maximize,
            differentiable=False,
        )
        super().__init__(params, defaults)
        self._denominator: torch.Tensor | None = None

    def _init_state(self, group: dict[str, Any], state: dict[str, Any]) -> None:
        """As torch's ``RMSprop._init_group`` (the step count a float32 scalar on the CPU)."""
        p = self.param
        state["step"] = self._new_step_count(dtype=torch.float32)
        state["square_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        if group["momentum"] > 0:
            state["momentum_buffer"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        if group["centered"]:
            state["grad_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)

    def _step(self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor) -> None:
        """torch's ``_multi_tensor_rmsprop`` for one real tensor, op for op."""
        if not state:
            self._init_state(group, state)
        if self._denominator is None or self._denominator.shape != self.param.shape:
            self._denominator = torch.empty_like(self.param)
        state["step"].add_(1.0)
        self._rmsprop(
            group, self.param, grad, {k: v for k, v in state.items() if k != "step"}, self._denominator
        )

    def _step_rows(
        self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor, rows: list[int]
    ) -> None:
        """The same ops, row by row (torch has no fused RMSprop to take a list at once)."""
        if self._denominator is None or self._denominator.shape != self.param.shape:
            self._denominator = torch.empty_like(self.param)
        for r in rows:
            state["step"][r].add_(1.0)
            buffers = {k: v[r] for k, v in state.items() if k != "step"}
            self._rmsprop(group, self.param[r], grad[r], buffers, self._denominator[r])

    @staticmethod
    def _rmsprop(
        group: dict[str, Any],
        param: torch.Tensor,
        grad: torch.Tensor,
        state: dict[str, torch.Tensor],
        avg: torch.Tensor,
    ) -> None:
        alpha, eps, lr = group["alpha"], group["eps"], group["lr"]
        if group["maximize"]:
            grad = grad.neg()
        if group["weight_decay"] != 0:
            grad = grad.add(param, alpha=group["weight_decay"])
        square_avg = state["square_avg"]
        square_avg.mul_(alpha).addcmul_(grad, grad, value=1 - alpha)
        if group["centered"]:
            grad_avg = state["grad_avg"]
            grad_avg.lerp_(grad, 1 - alpha)
            torch.addcmul(square_avg, grad_avg, grad_avg, value=-1, out=avg).sqrt_()
        else:
            torch.sqrt(square_avg, out=avg)
        avg.add_(eps)
        if group["momentum"] > 0:
            buf = state["momentum_buffer"]
            buf.mul_(group["momentum"]).addcdiv_(grad, avg)
            param.add_(buf, alpha=-lr)
        else:
            param.addcdiv_(grad, avg, value=-lr)
