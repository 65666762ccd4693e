"""A fast path (``dqnrepro.fast``; plain path: ``torch.optim``'s own classes, which ``fast_paths=false``
builds instead, ``plain_optimizer``). The ``optimizer`` group's classes: torch's Adam, AdamW, RAdam
and RMSprop for the learner's one flat tensor.

Interface (as ``torch.optim``'s): ``Adam(params, lr=..., ...)``, ``AdamW(...)``, ``RAdam(...)``,
``RMSprop(...)`` over exactly one parameter tensor, the learner's ``[K, N]`` flat parameters, with ``step()``,
``param_groups``, ``state``, ``state_dict()`` and ``load_state_dict()`` in torch.optim's format: torch's
lr schedulers drive them, and a checkpoint written with ``torch.optim.Adam``/``AdamW``/``RAdam``/``RMSprop``
loads into them (and theirs into torch's).

Why not torch.optim's own classes: the learner makes one optimiser call per update on one tensor, and
``torch.optim.Optimizer.step`` wraps its one fused kernel in per-call Python (step hooks, grad-mode
switches, grouping tensors by device and dtype, an ``import torch._dynamo`` and two graph breaks), a
visible part of a paper-cadence update at K = 1; and the first use of any of them imports
``torch._dynamo``, a visible part of every job's start-up (docs/performance.md measures both). These
classes call the same kernels with the same arguments in the same order, so the numbers are bit-identical
to torch.optim's (tests/test_optimizers.py). ``per_row_steps = True`` (a refilling population, whose rows
hold agents that began at different times) keeps one step count per row and adds ``step_rows(rows,
lrs)``: a step of only those rows, each with its own lr, as the same kernels over the rows' views (the
learner pads each row to a multiple of the vector width, so a row computes alike whether it is stepped
alone or with the others). The math is torch's: Adam (Kingma & Ba 2015), AdamW (Loshchilov & Hutter
2019), RAdam (Liu et al. 2020, "On the Variance of the Adaptive Learning Rate and Beyond"; decoupled
weight decay as AdamW's), RMSprop (Tieleman & Hinton 2012; centered as Graves 2013).
"""

from __future__ import annotations

import functools
from collections import OrderedDict, defaultdict
from collections.abc import Callable, Iterable
from typing import Any

import torch
from torch.optim.adam import adam as torch_adam
from torch.optim.radam import radam as torch_radam

from dqnrepro.registry import declare_interface, register

__all__ = ["Adam", "AdamW", "RAdam", "RMSprop"]


def _the_one_tensor(params: Iterable[torch.Tensor]) -> torch.Tensor:
    found = list(params)
    if len(found) != 1 or not isinstance(found[0], torch.Tensor):
        raise ValueError(
            f"takes exactly one parameter tensor (the learner's flat parameters), got {len(found)}"
        )
    return found[0]


def _check_range(name: str, value: float, low: float, high: float = float("inf")) -> None:
    if not (low <= value < high):
        raise ValueError(f"{name} ({value!r}) must be in [{low}, {high})")


class FlatOptimizer(torch.optim.Optimizer):
    """One parameter tensor, one param group. ``torch.optim.Optimizer.__init__`` is not called: its
    ``add_param_group`` imports torch._dynamo; the attributes torch's schedulers and hooks read are set
    here instead."""

    fused = False  # a fused step keeps its step count on the parameter's device, as torch's does
    per_row_steps = False  # one step count per row ([K]) instead of one for the tensor

    def __init__(self, params: Iterable[torch.Tensor], defaults: dict[str, Any]) -> None:
        self.param = _the_one_tensor(params)
        self.defaults = defaults
        self.param_groups = [{"params": [self.param], **defaults}]
        self.state: defaultdict[torch.Tensor, Any] = defaultdict(dict)
        for hooks in (
            "_optimizer_step_pre_hooks",
            "_optimizer_step_post_hooks",
            "_optimizer_state_dict_pre_hooks",
            "_optimizer_state_dict_post_hooks",
            "_optimizer_load_state_dict_pre_hooks",
            "_optimizer_load_state_dict_post_hooks",
        ):
            setattr(self, hooks, OrderedDict())

    def state_dict(self) -> dict[str, Any]:
        """torch.optim's layout: the state under parameter index 0, the group's settings beside it."""
        group = {k: v for k, v in self.param_groups[0].items() if k != "params"}
        state = self.state.get(self.param)
        return {"state": {0: dict(state)} if state else {}, "param_groups": [{**group, "params": [0]}]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Load torch.optim's layout, casting as torch does (state to the parameter's dtype and device; a
        fused (or capturable) step count to float32 on that device, any other kept as saved)."""
        groups = state_dict["param_groups"]
        if len(groups) != 1 or list(groups[0]["params"]) != [0]:
            raise ValueError("the saved optimiser state is not of one parameter tensor in one group")
        saved = state_dict["state"].get(0, {})
        state: dict[str, Any] = {}
        for key, value in saved.items():
            if not isinstance(value, torch.Tensor):
                state[key] = value
            elif key == "step":
                state[key] = (
                    value.to(device=self.param.device, dtype=torch.float32).clone()
                    if self._step_on_device(groups[0])
                    else value.clone()
                )
            else:
                state[key] = value.to(device=self.param.device, dtype=self.param.dtype).clone()
        self.state = defaultdict(dict)
        if state:
            self.state[self.param] = state
        group = {k: v for k, v in groups[0].items() if k != "params"}
        self.param_groups = [{**self.defaults, **group, "params": [self.param]}]

    def _step_on_device(self, saved_group: dict[str, Any]) -> bool:
        """Whether a loaded step count goes to float32 on the parameter's device (torch's rule, for the
        settings this class honours)."""
        return self.fused

    def zero_grad(self, set_to_none: bool = True) -> None:
        if set_to_none:
            self.param.grad = None
        elif self.param.grad is not None:
            self.param.grad.zero_()

    def step(self, closure: Callable[[], float] | None = None) -> None:  # type: ignore[override]
        if closure is not None:
            raise ValueError("closures are not supported: the learner computes its gradients itself")
        grad = self.param.grad
        if grad is None:
            return
        with torch.no_grad():
            self._step(self.param_groups[0], self.state[self.param], grad)

    def _init_state(self, group: dict[str, Any], state: dict[str, Any]) -> None:
        raise NotImplementedError

    def _step(self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor) -> None:
        raise NotImplementedError

    def step_rows(self, rows: list[int], lrs: list[float]) -> None:
        """Step only ``rows`` of the parameter, row ``rows[i]`` with lr ``lrs[i]`` (rows with the same lr
        in one call); needs ``per_row_steps``."""
        assert self.per_row_steps, "step_rows needs per_row_steps"
        grad = self.param.grad
        if grad is None or not rows:
            return
        group, state = self.param_groups[0], self.state[self.param]
        with torch.no_grad():
            if not state:
                self._init_state(group, state)
            for lr in dict.fromkeys(lrs):
                same = [r for r, row_lr in zip(rows, lrs, strict=True) if row_lr == lr]
                self._step_rows({**group, "lr": lr}, state, grad, same)

    def _step_rows(
        self, group: dict[str, Any], state: dict[str, Any], grad: torch.Tensor, rows: list[int]
    ) -> None:
        raise NotImplementedError

    def _new_step_count(self, **like: Any) -> torch.Tensor:
        """A zero step count: one per row with ``per_row_steps``, else one for the tensor."""
        shape = (self.param.shape[0],) if self.per_row_steps else ()
        return torch.zeros(shape, **like)


@register("optimizer", aliases=("dqnrepro.optimizers.Adam",))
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
        _check_range("lr", lr, 0.0)
        _check_range("eps", eps, 0.0)
        _check_range("betas[0]", betas[0], 0.0, 1.0)
        _check_range("betas[1]", betas[1], 0.0, 1.0)
        _check_range("weight_decay", weight_decay, 0.0)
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


@register("optimizer", aliases=("dqnrepro.optimizers.AdamW",))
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


@register("optimizer")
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
        _check_range("lr", float(lr), 0.0)
        _check_range("eps", eps, 0.0)
        _check_range("betas[0]", betas[0], 0.0, 1.0)
        _check_range("betas[1]", betas[1], 0.0, 1.0)
        _check_range("weight_decay", weight_decay, 0.0)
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


@register("optimizer", aliases=("dqnrepro.optimizers.RMSprop",))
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
        _check_range("lr", lr, 0.0)
        _check_range("eps", eps, 0.0)
        _check_range("alpha", alpha, 0.0)
        _check_range("momentum", momentum, 0.0)
        _check_range("weight_decay", weight_decay, 0.0)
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


# The plain path (``fast_paths=false``): torch.optim's own class for each of these, same settings.
PLAIN = {
    Adam: torch.optim.Adam,
    AdamW: torch.optim.AdamW,
    RAdam: torch.optim.RAdam,
    RMSprop: torch.optim.RMSprop,
}


def plain_optimizer(make_optimizer: Callable[..., Any]) -> Callable[..., Any]:
    """The optimizer group's factory (a ``functools.partial``) with torch.optim's class in place of this
    module's; any other factory as it is."""
    func = getattr(make_optimizer, "func", None)
    if func not in PLAIN:
        return make_optimizer
    assert isinstance(make_optimizer, functools.partial)
    return functools.partial(PLAIN[func], *make_optimizer.args, **make_optimizer.keywords)


declare_interface("optimizer", Callable)  # an optimizer option is a factory of the parameters (_partial_)
