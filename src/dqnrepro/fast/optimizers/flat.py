"""The base of the flat optimisers: one parameter tensor (the learner's ``[K, N]`` flat parameters), one
param group, torch.optim's state_dict format, and per-row steps.

Interface:
- ``FlatOptimizer(params, defaults)``: a ``torch.optim.Optimizer`` over exactly one tensor, with
  ``step()``, ``zero_grad()``, ``state_dict()`` / ``load_state_dict()`` in torch.optim's layout and, with
  ``per_row_steps = True``, ``step_rows(rows, lrs)``; a subclass gives ``_init_state``, ``_step`` and
  ``_step_rows``.
- ``check_range(name, value, low, high=inf)``: torch's check of a setting's range, its message.
"""

from __future__ import annotations

from collections import OrderedDict, defaultdict
from collections.abc import Callable, Iterable
from typing import Any

import torch

__all__ = ["FlatOptimizer", "check_range"]


def _the_one_tensor(params: Iterable[torch.Tensor]) -> torch.Tensor:
    found = list(params)
    if len(found) != 1 or not isinstance(found[0], torch.Tensor):
        raise ValueError(
            f"takes exactly one parameter tensor (the learner's flat parameters), got {len(found)}"
        )
    return found[0]


def check_range(name: str, value: float, low: float, high: float = float("inf")) -> None:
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
