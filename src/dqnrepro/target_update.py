"""Target-network update rules, applied in place on stacked parameters (no state_dict round trips).

Interface: ``maybe_update(clock, episode_ends, online, target)``, called once per env step after
learning. ``clock`` (``clocks.Clock``) counts the env steps each row's agent has taken (1 after its
first step) and says which rows a period is due for; ``episode_ends`` (``clocks.EpisodeEnds``) says, per
row, which episodes (0-based indices) ended on this step, ``due(period)`` the rows one of whose ended
episodes has an index that is a multiple of the period. Agents end episodes at different times, so
episode-based rules update only the agents whose episode just ended.
"""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from dqnrepro.clocks import Clock, EpisodeEnds
from dqnrepro.registry import declare_interface, register

PeriodUnit = Literal["env_steps", "episodes"]
PERIOD_UNITS = ("env_steps", "episodes")


@runtime_checkable
class TargetUpdate(Protocol):
    def maybe_update(
        self, clock: Clock, episode_ends: EpisodeEnds, online: nn.Module, target: nn.Module
    ) -> None: ...


declare_interface("target_update", TargetUpdate)


class _ParamLists:
    """The online and target parameters as two lists, built once: listing a module's parameters
    costs more than the fused update itself for a small MLP (docs/performance.md). The Parameter
    objects stay valid when the learner drops finished agents (it swaps their data)."""

    def __init__(self) -> None:
        self._modules: tuple[nn.Module, nn.Module] | None = None
        self.online: list[torch.Tensor] = []
        self.target: list[torch.Tensor] = []

    def __call__(self, online: nn.Module, target: nn.Module) -> _ParamLists:
        if self._modules is None or self._modules[0] is not online or self._modules[1] is not target:
            self._modules = (online, target)
            self.online = list(online.parameters())
            self.target = list(target.parameters())
        return self


@torch.no_grad()
def hard_copy(params: _ParamLists, agents: np.ndarray | None = None) -> None:
    """target <- online, for all agents or only ``agents`` (indices along the leading axis)."""
    if agents is None:
        torch._foreach_copy_(params.target, params.online)
        return
    index = torch.as_tensor(agents, dtype=torch.long, device=params.online[0].device)
    for t, o in zip(params.target, params.online, strict=True):
        t.index_copy_(0, index, o.index_select(0, index))


@torch.no_grad()
def polyak(params: _ParamLists, tau: float, agents: np.ndarray | None = None) -> None:
    """target <- tau * online + (1 - tau) * target, one fused call over all tensors (or over the rows
    ``agents`` of each)."""
    if agents is None:
        torch._foreach_lerp_(params.target, params.online, tau)
        return
    rows = agents.tolist()
    torch._foreach_lerp_(
        [t[r] for t in params.target for r in rows], [o[r] for o in params.online for r in rows], tau
    )


def _check_period(period: int, unit: str) -> None:
    if unit not in PERIOD_UNITS:
        raise ValueError(f"unit ({unit!r}) must be one of {list(PERIOD_UNITS)}")
    if int(period) < 1:
        raise ValueError(f"period ({period}) must be >= 1 {unit}")


def _check_tau(tau: float, every_env_steps: int) -> None:
    if not 0.0 < tau <= 1.0:
        raise ValueError(f"tau ({tau}) must be in (0, 1]")
    if int(every_env_steps) < 1:
        raise ValueError(f"every_env_steps ({every_env_steps}) must be >= 1")


@register("target_update")
class HardUpdate:
    """Copy the online weights every ``period`` env steps (Nature DQN) or episodes (the seed paper).

    In episodes, the copy happens when the episode with index e (0-based) ends and e % period == 0,
    as in PyTorch's DQN tutorial, which the paper follows (with E envs per agent: when one of the
    episodes that ended in the iteration has such an index).
    """

    def __init__(self, period: int = 1000, unit: PeriodUnit = "env_steps") -> None:
        _check_period(period, unit)
        self.period = int(period)
        self.unit = unit
        self.params = _ParamLists()

    def maybe_update(self, clock, episode_ends, online, target) -> None:
        if self.unit == "env_steps":
            if due := clock.due(self.period):
                hard_copy(self.params(online, target), due.index)  # index None: every row
            return
        due = np.flatnonzero(episode_ends.due(self.period))
        if due.size:
            hard_copy(self.params(online, target), due)


@register("target_update")
class SoftUpdate:
    """Polyak averaging every ``every_env_steps`` env steps (Lillicrap et al. 2016)."""

    def __init__(self, tau: float = 0.005, every_env_steps: int = 1) -> None:
        _check_tau(tau, every_env_steps)
        self.tau = float(tau)
        self.every_env_steps = int(every_env_steps)
        self.params = _ParamLists()

    def maybe_update(self, clock, episode_ends, online, target) -> None:
        if due := clock.due(self.every_env_steps):
            polyak(self.params(online, target), self.tau, due.index)  # index None: every row


@register("target_update")
class SoftAndHardUpdate:
    """The seed paper's rule: a soft update every step and, on top, a hard copy every ``period`` units."""

    def __init__(
        self, tau: float = 0.005, every_env_steps: int = 1, period: int = 1000, unit: PeriodUnit = "episodes"
    ) -> None:
        self.soft = SoftUpdate(tau, every_env_steps)
        self.hard = HardUpdate(period, unit)

    def maybe_update(self, clock, episode_ends, online, target) -> None:
        self.soft.maybe_update(clock, episode_ends, online, target)
        self.hard.maybe_update(clock, episode_ends, online, target)
