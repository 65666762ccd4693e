"""torch.optim's RAdam (Liu et al. 2020, "On the Variance of the Adaptive Learning Rate and Beyond";
decoupled weight decay as AdamW's) on the one flat tensor, through torch's own functional ``radam``.

Interface:
- ``RAdam(params, lr=1e-3, betas=(0.9, 0.999), eps=1e-8, weight_decay=0, decoupled_weight_decay=False,
  *, foreach, maximize, capturable, differentiable)``: torch.optim.RAdam's settings and numbers.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch.optim.radam import radam as torch_radam

from dqnrepro.fast.optimizers.flat import FlatOptimizer, check_range
from dqnrepro.registry import register

__all__ = ["RAdam"]


@register("optimizer", name="dqnrepro.fast.optimizers.RAdam")
class RAdam(FlatOptimizer):
    """torch.optim.RAdam's settings and numbers: torch's own foreach (or for-loop) implementation through
    its functional API (torch has no fused RAdam), over the one tensor or the stepped rows' views.

    ``differentiable`` is accepted for torch's signature and must stay false (the learner steps under
    ``no_grad``); ``capturable`` keeps the step count on the parameter's device, as torch's does."""

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float | torch.Tensor = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 0,  # torch's defaults, types included: a saved group's repr is theirs
        decoupled_weight_decay: bool = False,
        *,
        foreach: bool | None = None,
        maximize: bool = False,
        capturable: bool = False,
        differentiable: bool = False,
    ) -> None:
        if isinstance(lr, torch.Tensor) and lr.numel() != 1:
            raise ValueError("Tensor lr must be 1-element")
        check_range("lr", float(lr), 0.0)
        check_range("eps", eps, 0.0)
        check_range("betas[0]", betas[0], 0.0, 1.0)
        check_range("betas[1]", betas[1], 0.0, 1.0)
        check_range("weight_decay", weight_decay, 0.0)
        if differentiable:
            raise ValueError("differentiable=True is not supported: the learner steps under no_grad")
        defaults = dict(
            lr=lr,
            betas=betas,
            eps=eps,
            weight_decay=weight_decay,
            maximize=maximize,
            foreach=foreach,
            capturable=capturable,
            decoupled_weight_decay=decoupled_weight_decay,
            differentiable=differentiable,
        )
        super().__init__(params, defaults)

    def _step_on_device(self, saved_group: dict[str, Any]) -> bool:
        return bool(saved_group.get("capturable", False))

    def _init_state(self, group: dict[str, Any], state: dict[str, Any]) -> None:
        """As torch's ``RAdam._init_group``: the step count a float32 scalar (float64 under a float64
        default dtype) on the CPU, or on the parameter's device when capturable."""
        p = self.param
        dtype = torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32
        device = p.device if group["capturable"] else None
        state["step"] = self._new_step_count(dtype=dtype, device=device)
        state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)

    def _step(self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor) -> None:
        if not state:
            self._init_state(group, state)
        if self.per_row_steps:
            self._step_rows(group, state, grad, list(range(self.param.shape[0])))
            return
        self._radam(group, [self.param], [grad], [state["exp_avg"]], [state["exp_avg_sq"]], [state["step"]])

    def _step_rows(
        self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor, rows: list[int]
    ) -> None:
        self._radam(
            group,
            [self.param[r] for r in rows],
            [grad[r] for r in rows],
            [state["exp_avg"][r] for r in rows],
            [state["exp_avg_sq"][r] for r in rows],
            [state["step"][r] for r in rows],
        )

    def _radam(
        self,
        group: dict[str, Any],
        params: list[torch.Tensor],
        grads: list[torch.Tensor],
        exp_avgs: list[torch.Tensor],
        exp_avg_sqs: list[torch.Tensor],
        steps: list[torch.Tensor],
    ) -> None:
        """torch's functional ``radam`` with the arguments ``torch.optim.RAdam.step`` gives it (its
        ``torch._disable_dynamo`` wrapper only acts while compiling, so no torch._dynamo import)."""
        beta1, beta2 = group["betas"]
        torch_radam(
            params,
            grads,
            exp_avgs,
            exp_avg_sqs,
            steps,
            beta1=beta1,
            beta2=beta2,
            lr=group["lr"],
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
            foreach=group["foreach"],
            capturable=group["capturable"],
            differentiable=group["differentiable"],
            decoupled_weight_decay=group["decoupled_weight_decay"],
            has_complex=torch.is_complex(self.param),
        )
