"""The DQN learner of a population: greedy action selection and one gradient update for all K agents.

Independence is exact: each agent's loss is the mean over its own minibatch, the K losses are summed
(so d loss / d theta_k involves agent k alone), gradients are clipped per agent, and the optimiser is
element-wise over the stacked parameters, i.e. K independent optimisers.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dqnrepro.losses import Loss, discount, double_q_learning_target, q_learning_target
from dqnrepro.replay import Batch


@dataclass
class UpdateStats:
    loss: torch.Tensor  # [K], detached
    q_mean: torch.Tensor  # [K] mean Q(s, a) of the minibatch, detached


def clip_grad_norm_per_agent_(params: list[nn.Parameter], max_norm: float) -> torch.Tensor:
    """Scale each agent's gradient (all its tensors together) to norm <= max_norm; returns norms [K]."""
    grads = [p.grad for p in params if p.grad is not None]
    squared = torch.stack([g.pow(2).flatten(1).sum(1) for g in grads]).sum(0)
    norms = squared.sqrt()
    scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))
    return norms


class DQNLearner:
    def __init__(
        self,
        online: nn.Module,
        target: nn.Module,
        optimizer: torch.optim.Optimizer,
        loss: Loss,
        gamma: float,
        double_dqn: bool = False,
        bootstrap_on_truncation: bool = True,
        grad_clip_value: float | None = None,
        grad_clip_norm: float | None = None,
    ) -> None:
        self.online = online
        self.target = target
        self.optimizer = optimizer
        self.loss = loss
        self.gamma = gamma
        self.double_dqn = double_dqn
        self.bootstrap_on_truncation = bootstrap_on_truncation
        self.grad_clip_value = grad_clip_value
        self.grad_clip_norm = grad_clip_norm
        self.params = list(online.parameters())
        self.updates = 0  # gradient updates so far (the same for every agent)

    @torch.inference_mode()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``[K, *obs_shape]`` (one per agent) -> argmax actions ``[K]``."""
        return self.online(obs.unsqueeze(1)).squeeze(1).argmax(dim=-1)

    def td_target(self, batch: Batch) -> torch.Tensor:
        with torch.no_grad():
            discount_t = discount(self.gamma, batch.terminated, batch.truncated, self.bootstrap_on_truncation)
            q_t = self.target(batch.next_obs)
            if self.double_dqn:
                return double_q_learning_target(batch.reward, discount_t, q_t, self.online(batch.next_obs))
            return q_learning_target(batch.reward, discount_t, q_t)

    def update(self, batch: Batch) -> UpdateStats:
        target = self.td_target(batch)
        q_tm1 = self.online(batch.obs).gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)  # [K, B]
        per_agent_loss = self.loss(q_tm1, target).mean(dim=-1)  # [K]
        self.optimizer.zero_grad(set_to_none=True)
        per_agent_loss.sum().backward()
        if self.grad_clip_value is not None:
            torch.nn.utils.clip_grad_value_(self.params, self.grad_clip_value)
        if self.grad_clip_norm is not None:
            clip_grad_norm_per_agent_(self.params, self.grad_clip_norm)
        self.optimizer.step()
        self.updates += 1
        return UpdateStats(per_agent_loss.detach(), q_tm1.detach().mean(dim=-1))
