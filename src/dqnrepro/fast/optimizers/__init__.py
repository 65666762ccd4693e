"""A fast path (``dqnrepro.fast``; plain path: ``torch.optim``'s own classes, which ``fast_paths=false``
builds instead, ``plain_optimizer``). The ``optimizer`` group's classes: torch's Adam, AdamW, RAdam
and RMSprop for the learner's one flat tensor.

Interface (as ``torch.optim``'s): ``Adam(params, lr=..., ...)``, ``AdamW(...)``, ``RAdam(...)``,
``RMSprop(...)`` over exactly one parameter tensor, the learner's ``[K, N]`` flat parameters, with ``step()``,
``param_groups``, ``state``, ``state_dict()`` and ``load_state_dict()`` in torch.optim's format: torch's
lr schedulers drive them, and a checkpoint written with ``torch.optim.Adam``/``AdamW``/``RAdam``/``RMSprop``
loads into them (and theirs into torch's). Every name is given here, as ``dqnrepro.fast.optimizers.<name>``
(the ``_target_``s of conf/optimizer/ and the names the classes are registered under).

The package, one module per idea, layered inside (``plain`` > ``adam`` | ``radam`` | ``rmsprop`` >
``flat``):
- ``flat.py``: ``FlatOptimizer``, the base: one tensor, one group, torch.optim's state_dict format, per-row
  steps (``step_rows``); ``check_range``;
- ``adam.py``: ``Adam``, ``AdamW``; ``radam.py``: ``RAdam``; ``rmsprop.py``: ``RMSprop``;
- ``plain.py``: ``PLAIN`` and ``plain_optimizer``, the ``fast_paths=false`` choice of torch.optim's classes.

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

from collections.abc import Callable

from dqnrepro.fast.optimizers.adam import Adam, AdamW
from dqnrepro.fast.optimizers.flat import FlatOptimizer
from dqnrepro.fast.optimizers.plain import PLAIN, plain_optimizer
from dqnrepro.fast.optimizers.radam import RAdam
from dqnrepro.fast.optimizers.rmsprop import RMSprop
from dqnrepro.registry import declare_interface

__all__ = ["PLAIN", "Adam", "AdamW", "FlatOptimizer", "RAdam", "RMSprop", "plain_optimizer"]

declare_interface("optimizer", Callable)  # an optimizer option is a factory of the parameters (_partial_)
