"""DQN (Mnih et al. 2015, "Human-level control through deep reinforcement learning"): regress Q(s, a)
on the one-step (or n-step) target r + gamma^n max_a' Q_target(s', a'); Double DQN (van Hasselt et al.
2016) picks a' with the online network instead (``agent.double_dqn``).

``conf/learner/dqn.yaml``; the loss (Huber, MSE) is the ``loss`` group's.
"""

from __future__ import annotations

import functools
from typing import cast

import torch

from dqnrepro.learners import PopulationLearner, UpdateStats
from dqnrepro.losses import double_q_learning_target, q_learning_target
from dqnrepro.networks import MLP
from dqnrepro.replay import Batch


class DQNLearner(PopulationLearner):
    """Expected-value Q-learning for a population; gradients by hand where the network offers it."""

    @functools.cached_property
    def manual_backward(self) -> bool:
        """The network and the loss both know their gradients: skip autograd (same numbers, faster)."""
        network_can = bool(getattr(self.online, "has_manual_backward", False))
        return network_can and hasattr(self.loss, "value_and_grad")

    def td_target(self, batch: Batch) -> torch.Tensor:
        with torch.no_grad():
            discount_t = self.bootstrap_discount(batch)
            q_t = self.target(batch.next_obs)
            if self.double_dqn:
                return double_q_learning_target(batch.reward, discount_t, q_t, self.online(batch.next_obs))
            return q_learning_target(batch.reward, discount_t, q_t)

    def compute_grads(self, batch: Batch) -> UpdateStats:
        """Fill the gradient of every agent's mean loss (importance-weighted if the batch has weights)."""
        loss, q_tm1, target = self._grads(batch)
        priority = q_tm1 - target if batch.weights is not None else None
        return UpdateStats(loss, q_tm1.mean(dim=-1), priority)

    def _grads(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(loss [K], Q(s, a) [K, B], target [K, B]), detached, with the gradient filled."""
        target = self.td_target(batch)
        action = batch.action.unsqueeze(-1)
        if self.manual_backward:
            network = cast(MLP, self.online)
            with torch.no_grad():
                q, saved = network.forward_with_activations(batch.obs, self.compute_dtype)
                q_tm1 = q.gather(-1, action).squeeze(-1)  # [K, B]
                value, grad = self.loss.value_and_grad(q_tm1, target)
                if batch.weights is not None:
                    value, grad = value * batch.weights, grad * batch.weights
                grad_q = torch.zeros_like(q).scatter_(-1, action, grad.div_(q_tm1.shape[-1]).unsqueeze(-1))
                network.backward_into_grads(saved, grad_q)
                return value.mean(dim=-1), q_tm1, target
        q_tm1 = self.online(batch.obs).gather(-1, action).squeeze(-1)
        value = self.loss(q_tm1, target)
        if batch.weights is not None:
            value = value * batch.weights
        per_agent_loss = value.mean(dim=-1)  # [K]
        self.apply_gradient(per_agent_loss)
        return per_agent_loss.detach(), q_tm1.detach(), target
