"""The plain path of the optimizer group (``fast_paths=false``): torch.optim's own class in place of each
flat optimiser, with the same settings.

Interface:
- ``PLAIN``: each flat optimiser class -> torch.optim's class it reproduces.
- ``plain_optimizer(make_optimizer)``: the optimizer group's factory (a ``functools.partial``) with
  torch.optim's class in place of the flat one; any other factory as it is.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import torch

from dqnrepro.fast.optimizers.adam import Adam, AdamW
from dqnrepro.fast.optimizers.radam import RAdam
from dqnrepro.fast.optimizers.rmsprop import RMSprop

__all__ = ["PLAIN", "plain_optimizer"]

# The plain path (``fast_paths=false``): torch.optim's own class for each of these, same settings.
PLAIN = {
    Adam: torch.optim.Adam,
    AdamW: torch.optim.AdamW,
    RAdam: torch.optim.RAdam,
    RMSprop: torch.optim.RMSprop,
}


def plain_optimizer(make_optimizer: Callable[..., Any]) -> Callable[..., Any]:
    """The optimizer group's factory (a ``functools.partial``) with torch.optim's class in place of the
    flat one; any other factory as it is."""
    func = getattr(make_optimizer, "func", None)
    if func not in PLAIN:
        return make_optimizer
    assert isinstance(make_optimizer, functools.partial)
    return functools.partial(PLAIN[func], *make_optimizer.args, **make_optimizer.keywords)
