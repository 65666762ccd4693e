"""Learners: what turns a minibatch into one gradient update for all K agents of a population.

Interface (``PopulationLearner``): built by ``conf/learner/<name>.yaml`` with Hydra's ``instantiate``;
the loop passes the runtime facts and the shared ``agent.*`` settings as keyword arguments
(``network``, ``make_optimizer``, ``make_lr_schedule``, ``loss``, ``gamma``, ``double_dqn``,
``bootstrap_on_truncation``, ``grad_clip_value``, ``grad_clip_norm``); the YAML holds only what is the
learner's own. The loop calls:

- ``greedy_actions(obs [K, *obs_shape]) -> [K]``: the action each agent's policy takes;
- ``update(batch) -> UpdateStats``: one gradient step of every agent (loss, mean Q, TD errors for PER);
- ``keep_agents(rows)``: keep only these rows (agents that finished cost nothing afterwards);
- ``state_dict()`` / ``load_state_dict()``: the population's rows, for its checkpoint;
- ``agent_state(row)``: one agent's part, in the per-layer format of ``seed<N>/checkpoint.pt``.

A new learner is a module here with a subclass that implements ``compute_grads`` (and, if it changes
what a greedy action is, ``greedy_actions``), plus one YAML in ``conf/learner/``; the loop does not
change. Independence is exact: each agent's loss is the mean over its own minibatch, the K losses are
summed (so d loss / d theta_k involves agent k alone), gradients are clipped per agent, and the
optimiser is element-wise over the stacked parameters, i.e. K independent optimisers.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
from torch import nn

from dqnrepro.checkpoint import agent_slice
from dqnrepro.losses import Loss
from dqnrepro.networks import flatten_parameters, select_agents_
from dqnrepro.replay import Batch

LRSchedule = torch.optim.lr_scheduler.LRScheduler
MakeOptimizer = Callable[[list[nn.Parameter]], torch.optim.Optimizer]
MakeLRSchedule = Callable[[torch.optim.Optimizer], LRSchedule | None]


@dataclass
class UpdateStats:
    loss: torch.Tensor  # [K], detached
    q_mean: torch.Tensor  # [K] mean Q(s, a) of the minibatch, detached
    td_error: torch.Tensor | None = None  # [K, B] Q(s, a) - target, for prioritized replay only


def clip_grad_norm_per_agent_(params: list[nn.Parameter], max_norm: float) -> torch.Tensor:
    """Scale each agent's gradient (all its tensors together) to norm <= max_norm; returns norms [K]."""
    grads = [p.grad for p in params if p.grad is not None]
    squared = torch.stack([g.pow(2).flatten(1).sum(1) for g in grads]).sum(0)
    norms = squared.sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norms


def constant_lr(optimizer: torch.optim.Optimizer) -> None:
    """The ``lr_schedule=constant`` option: keep the optimiser's lr (no scheduler to step)."""
    return None


class PopulationLearner:
    """Owns the online and target networks and the optimiser of a population.

    Both networks' parameters are moved into one ``[K, N]`` tensor each (``flatten_parameters``), and
    the optimiser is built on that single tensor: one optimiser call per update however many layers.
    Subclasses say what the gradient is (``compute_grads``); clipping and the step are shared.
    """

    def __init__(
        self,
        *,
        network: nn.Module,
        make_optimizer: MakeOptimizer,
        loss: Loss,
        gamma: float,
        make_lr_schedule: MakeLRSchedule = constant_lr,
        double_dqn: bool = False,
        bootstrap_on_truncation: bool = True,
        grad_clip_value: float | None = None,
        grad_clip_norm: float | None = None,
    ) -> None:
        self.online = network
        self.target = copy.deepcopy(network).requires_grad_(False)
        self.flat_online = flatten_parameters(self.online)
        self.flat_target = flatten_parameters(self.target)
        self.optimizer = make_optimizer([self.flat_online])
        self.lr_schedule = make_lr_schedule(self.optimizer)
        self.loss = loss
        self.gamma = gamma
        self.double_dqn = double_dqn
        self.bootstrap_on_truncation = bootstrap_on_truncation
        self.grad_clip_value = grad_clip_value
        self.grad_clip_norm = grad_clip_norm
        self.params = list(self.online.parameters())  # views of flat_online
        self.grads = self._grad_views()
        self.updates = 0  # gradient updates so far (the same for every agent)

    @property
    def num_agents(self) -> int:
        return self.flat_online.shape[0]

    @property
    def lr(self) -> float:
        return float(self.optimizer.param_groups[0]["lr"])

    def keep_agents(self, rows: Sequence[int] | np.ndarray | torch.Tensor) -> None:
        """Keep the agents at positions ``rows`` (in that order) and drop the others: networks,
        optimiser state and gradients. Agents that finished their budget then cost no compute."""
        index = torch.as_tensor(rows).to(self.flat_online.device)
        select_agents_(self.online, self.flat_online, index)
        select_agents_(self.target, self.flat_target, index)
        for state in self.optimizer.state.values():
            for key, value in state.items():
                if isinstance(value, torch.Tensor) and value.dim() >= 1:  # a shared step count has dim 0
                    state[key] = value.index_select(0, index)
        self.grads = self._grad_views()

    def state_dict(self) -> dict:
        """Everything an update depends on, for the population's checkpoint (its live agents' rows)."""
        return {
            "online": self.flat_online.detach().cpu().clone(),
            "target": self.flat_target.detach().cpu().clone(),
            "optimizer": self.optimizer.state_dict(),
            "lr_schedule": self.lr_schedule.state_dict() if self.lr_schedule is not None else None,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self.flat_online.copy_(state["online"])
            self.flat_target.copy_(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.lr_schedule is not None and state["lr_schedule"] is not None:
            self.lr_schedule.load_state_dict(state["lr_schedule"])
        self.updates = int(state["updates"])

    def agent_state(self, row: int) -> dict:
        """Row ``row``'s networks and optimiser state, per layer, each tensor cut to ``[1, ...]``."""
        rows = self.num_agents
        return {
            "online": agent_slice(self.online.state_dict(), row, rows),
            "target": agent_slice(self.target.state_dict(), row, rows),
            "optimizer": agent_slice(self.optimizer.state_dict(), row, rows),
            "lr_schedule": self.lr_schedule.state_dict() if self.lr_schedule else None,
        }

    def finite_rows(self) -> list[bool]:
        """Per row: are all of its online weights finite (one host sync)."""
        return torch.isfinite(self.flat_online).all(dim=1).tolist()

    def _grad_views(self) -> list[torch.Tensor]:
        """Each parameter's gradient: a view of flat_online.grad."""
        grads = [p.grad for p in self.params]
        assert all(g is not None for g in grads)
        return cast(list[torch.Tensor], grads)

    @torch.inference_mode()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``[K, *obs_shape]`` (one per agent) -> argmax actions ``[K]``."""
        return self.online(obs.unsqueeze(1)).squeeze(1).argmax(dim=-1)

    def compute_grads(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Fill ``flat_online.grad`` with the gradient of every agent's mean loss; returns
        (loss [K], Q(s, a) [K, B], target [K, B]), detached."""
        raise NotImplementedError

    def update(self, batch: Batch) -> UpdateStats:
        loss, q_tm1, target = self.compute_grads(batch)
        grad = self.flat_online.grad
        assert grad is not None
        if self.grad_clip_value is not None:
            grad.clamp_(-self.grad_clip_value, self.grad_clip_value)
        if self.grad_clip_norm is not None:
            clip_grad_norm_per_agent_([self.flat_online], self.grad_clip_norm)
        self.optimizer.step()
        if self.lr_schedule is not None:
            self.lr_schedule.step()
        self.updates += 1
        td_error = q_tm1 - target if batch.weights is not None else None
        return UpdateStats(loss, q_tm1.mean(dim=-1), td_error)
