"""The DQN learner of a population: greedy action selection and one gradient update for all K agents.

Independence is exact: each agent's loss is the mean over its own minibatch, the K losses are summed
(so d loss / d theta_k involves agent k alone), gradients are clipped per agent, and the optimiser is
element-wise over the stacked parameters, i.e. K independent optimisers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import torch
from torch import nn

from dqnrepro.losses import Loss, discount, double_q_learning_target, q_learning_target
from dqnrepro.networks import MLP, flatten_parameters, select_agents_
from dqnrepro.replay import Batch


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


LRSchedule = torch.optim.lr_scheduler.LRScheduler


def constant_lr(optimizer: torch.optim.Optimizer) -> None:
    """The ``lr_schedule=constant`` option: keep the optimiser's lr (no scheduler to step)."""
    return None


class DQNLearner:
    """Owns the online and target networks and the optimiser of a population.

    Both networks' parameters are moved into one ``[K, N]`` tensor each (``flatten_parameters``), and
    the optimiser is built on that single tensor: one optimiser call per update however many layers.
    """

    def __init__(
        self,
        online: nn.Module,
        target: nn.Module,
        make_optimizer: Callable[[list[nn.Parameter]], torch.optim.Optimizer],
        loss: Loss,
        gamma: float,
        double_dqn: bool = False,
        bootstrap_on_truncation: bool = True,
        grad_clip_value: float | None = None,
        grad_clip_norm: float | None = None,
        make_lr_schedule: Callable[[torch.optim.Optimizer], LRSchedule | None] = constant_lr,
    ) -> None:
        self.online = online
        self.target = target.requires_grad_(False)
        self.flat_online = flatten_parameters(online)
        self.flat_target = flatten_parameters(target)
        self.optimizer = make_optimizer([self.flat_online])
        self.lr_schedule = make_lr_schedule(self.optimizer)
        self.loss = loss
        self.gamma = gamma
        self.double_dqn = double_dqn
        self.bootstrap_on_truncation = bootstrap_on_truncation
        self.grad_clip_value = grad_clip_value
        self.grad_clip_norm = grad_clip_norm
        self.params = list(online.parameters())  # views of flat_online
        self.grads = self._grad_views()
        self.manual_backward = bool(getattr(online, "has_manual_backward", False)) and hasattr(
            loss, "value_and_grad"
        )
        self.updates = 0  # gradient updates so far (the same for every agent)

    @property
    def num_agents(self) -> int:
        return self.flat_online.shape[0]

    def keep_agents(self, index: torch.Tensor) -> None:
        """Keep the agents at positions ``index`` (in that order) and drop the others: networks,
        optimiser state and gradients. Agents that finished their budget then cost no compute."""
        index = index.to(self.flat_online.device)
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

    def _grad_views(self) -> list[torch.Tensor]:
        """Each parameter's gradient: a view of flat_online.grad."""
        grads = [p.grad for p in self.params]
        assert all(g is not None for g in grads)
        return cast(list[torch.Tensor], grads)

    @torch.inference_mode()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``[K, *obs_shape]`` (one per agent) -> argmax actions ``[K]``."""
        return self.online(obs.unsqueeze(1)).squeeze(1).argmax(dim=-1)

    def td_target(self, batch: Batch) -> torch.Tensor:
        with torch.no_grad():
            discount_t = discount(self.gamma, batch.terminated, batch.truncated, self.bootstrap_on_truncation)
            if batch.n_steps is not None:  # an n-step return bootstraps gamma^n later
                discount_t = discount_t * self.gamma ** (batch.n_steps - 1).to(discount_t.dtype)
            q_t = self.target(batch.next_obs)
            if self.double_dqn:
                return double_q_learning_target(batch.reward, discount_t, q_t, self.online(batch.next_obs))
            return q_learning_target(batch.reward, discount_t, q_t)

    def compute_grads(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Fill the gradient of every agent's mean loss (importance-weighted if the batch has weights);
        returns (loss [K], Q(s, a) [K, B], target [K, B]), detached."""
        target = self.td_target(batch)
        action = batch.action.unsqueeze(-1)
        if self.manual_backward:
            network = cast(MLP, self.online)
            with torch.no_grad():
                q, inputs = network.forward_with_activations(batch.obs)
                q_tm1 = q.gather(-1, action).squeeze(-1)  # [K, B]
                value, grad = self.loss.value_and_grad(q_tm1, target)
                if batch.weights is not None:
                    value, grad = value * batch.weights, grad * batch.weights
                grad_q = torch.zeros_like(q).scatter_(-1, action, grad.div_(q_tm1.shape[-1]).unsqueeze(-1))
                network.backward_into_grads(inputs, grad_q)
                return value.mean(dim=-1), q_tm1, target
        q_tm1 = self.online(batch.obs).gather(-1, action).squeeze(-1)
        value = self.loss(q_tm1, target)
        if batch.weights is not None:
            value = value * batch.weights
        per_agent_loss = value.mean(dim=-1)  # [K]
        # The K losses summed: d loss / d theta_k involves agent k alone.
        grads = torch.autograd.grad(per_agent_loss.sum(), self.params)
        torch._foreach_copy_(self.grads, list(grads))
        return per_agent_loss.detach(), q_tm1.detach(), target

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
