"""torch.optim's Adam and AdamW (Kingma & Ba 2015; Loshchilov & Hutter 2019) on the one flat tensor: the
same kernels with the same arguments, so the same numbers bit for bit.

Interface:
- ``Adam(params, lr=1e-3, betas=(0.9, 0.999), eps=1e-8, weight_decay=0, amsgrad=False, *, maximize,
  foreach, fused)``: torch.optim.Adam's settings; ``fused=True`` calls the fused kernel directly.
- ``AdamW(...)``: the same with decoupled weight decay (default 0.01, as torch's).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch.optim.adam import adam as torch_adam

from dqnrepro.fast.optimizers.flat import FlatOptimizer, check_range
from dqnrepro.registry import register

__all__ = ["Adam", "AdamW"]


@register("optimizer", name="dqnrepro.fast.optimizers.Adam", aliases=("dqnrepro.optimizers.Adam",))
class Adam(FlatOptimizer):
    """torch.optim.Adam's settings and numbers. ``fused=True`` calls the fused kernel directly;
    ``fused=False`` runs torch's own foreach (or for-loop) implementation through its functional API."""

    decoupled_weight_decay = False

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 0,  # torch's defaults, types included: a saved group's repr is theirs
        amsgrad: bool = False,
        *,
        maximize: bool = False,
        foreach: bool | None = None,
        fused: bool | None = None,
    ) -> None:
        check_range("lr", lr, 0.0)
        check_range("eps", eps, 0.0)
        check_range("betas[0]", betas[0], 0.0, 1.0)
        check_range("betas[1]", betas[1], 0.0, 1.0)
        check_range("weight_decay", weight_decay, 0.0)
        if fused and foreach:
            raise ValueError("fused and foreach cannot both be true")
        self.fused = bool(fused)
        defaults = dict(
            lr=lr,
            betas=betas,
            eps=eps,
            weight_decay=weight_decay,
            amsgrad=amsgrad,
            maximize=maximize,
            foreach=foreach,
            capturable=False,
            differentiable=False,
            fused=fused,
            decoupled_weight_decay=self.decoupled_weight_decay,
        )
        super().__init__(params, defaults)
        if self.fused and self.param.device.type not in ("cpu", "cuda"):
            raise ValueError(f"fused Adam runs on cpu and cuda, not {self.param.device.type}")

    def _init_state(self, group: dict[str, Any], state: dict[str, Any]) -> None:
        """As torch's ``Adam._init_group`` (fused: a float32 step count on the parameter's device)."""
        p = self.param
        state["step"] = (
            self._new_step_count(dtype=torch.float32, device=p.device)
            if self.fused
            else self._new_step_count(dtype=torch.get_default_dtype())
        )
        state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        if group["amsgrad"]:
            state["max_exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)

    def _step(self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor) -> None:
        if not state:
            self._init_state(group, state)
        if self.per_row_steps:
            self._step_rows(group, state, grad, list(range(self.param.shape[0])))
            return
        keys = ("exp_avg", "exp_avg_sq", *(("max_exp_avg_sq",) if group["amsgrad"] else ()))
        self._adam(group, [self.param], [grad], {k: [state[k]] for k in keys}, [state["step"]])

    def _step_rows(
        self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor, rows: list[int]
    ) -> None:
        keys = ("exp_avg", "exp_avg_sq", *(("max_exp_avg_sq",) if group["amsgrad"] else ()))
        steps = state["step"]
        self._adam(
            group,
            [self.param[r] for r in rows],
            [grad[r] for r in rows],
            {k: [state[k][r] for r in rows] for k in keys},
            [steps[r] for r in rows],
        )

    def _adam(
        self,
        group: dict[str, Any],
        params: list[torch.Tensor],
        grads: list[torch.Tensor],
        buffers: dict[str, list[torch.Tensor]],
        steps: list[torch.Tensor],
    ) -> None:
        beta1, beta2 = group["betas"]
        max_exp_avg_sqs = buffers.get("max_exp_avg_sq", [])
        common = dict(
            amsgrad=group["amsgrad"],
            lr=group["lr"],
            beta1=beta1,
            beta2=beta2,
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
            grad_scale=None,
            found_inf=None,
        )
        if not self.fused:
            torch_adam(
                params,
                grads,
                buffers["exp_avg"],
                buffers["exp_avg_sq"],
                max_exp_avg_sqs,
                steps,
                foreach=group["foreach"],
                capturable=False,
                differentiable=False,
                fused=False,
                has_complex=False,
                decoupled_weight_decay=self.decoupled_weight_decay,
                **common,
            )
            return
        # torch's _fused_adam, minus its grouping by device (one tensor) and its grad-scaler branches
        torch._foreach_add_(steps, 1)
        kernel = torch._fused_adamw_ if self.decoupled_weight_decay else torch._fused_adam_
        kernel(params, grads, buffers["exp_avg"], buffers["exp_avg_sq"], max_exp_avg_sqs, steps, **common)


@register("optimizer", name="dqnrepro.fast.optimizers.AdamW", aliases=("dqnrepro.optimizers.AdamW",))
class AdamW(Adam):
    """torch.optim.AdamW: Adam with decoupled weight decay (default 0.01, as torch's)."""

    decoupled_weight_decay = True

    def __init__(
        self,
        params: Iterable[torch.Tensor],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 1e-2,
        amsgrad: bool = False,
        *,
        maximize: bool = False,
        foreach: bool | None = None,
        fused: bool | None = None,
    ) -> None:
        super().__init__(
            params, lr, betas, eps, weight_decay, amsgrad, maximize=maximize, foreach=foreach, fused=fused
        )
