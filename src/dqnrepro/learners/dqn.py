"""DQN (Mnih et al. 2015, "Human-level control through deep reinforcement learning"): regress Q(s, a)
on the one-step (or n-step) target r + gamma^n max_a' Q_target(s', a'); Double DQN (van Hasselt et al.
2016) picks a' with the online network instead (``agent.double_dqn``).

``conf/learner/dqn.yaml``; the loss (Huber, MSE) is the ``loss`` group's.
"""

from __future__ import annotations

import functools
from typing import cast

import torch

from dqnrepro.fast import backward
from dqnrepro.learners import PopulationLearner, UpdateStats
from dqnrepro.losses import Loss, double_q_learning_target, q_learning_target
from dqnrepro.networks import MLP
from dqnrepro.registry import register
from dqnrepro.replay import Batch


def td_loss(
    q_tm1: torch.Tensor, target: torch.Tensor, loss: Loss, weights: torch.Tensor | None
) -> torch.Tensor:
    """Each agent's loss ``[K]``: the mean over its minibatch of w_b * loss(Q(s_b, a_b) - y_b), with
    Q(s_b, a_b) ``q_tm1`` ``[K, B]``, the target y_b ``[K, B]`` held fixed, and w_b PER's importance
    weights (1 without PER)."""
    value = loss(q_tm1, target)
    if weights is not None:
        value = value * weights
    return value.mean(dim=-1)


@register("learner")
class DQNLearner(PopulationLearner):
    """Expected-value Q-learning for a population."""

    def td_target(self, batch: Batch) -> torch.Tensor:
        """y = r + discount * max_a' Q_target(s', a') (Double DQN: Q_target(s', argmax_a' Q_online(s', a'))),
        discount = gamma^n, or 0 where bootstrapping ends."""
        with torch.no_grad():
            discount_t = self.bootstrap_discount(batch)
            q_t = self.target(batch.next_obs)
            if self.double_dqn:
                return double_q_learning_target(batch.reward, discount_t, q_t, self.online(batch.next_obs))
            return q_learning_target(batch.reward, discount_t, q_t)

    def compute_grads(self, batch: Batch) -> UpdateStats:
        """Fill the gradient of every agent's ``td_loss``."""
        target = self.td_target(batch)
        if self.fast_backward:  # the same loss's gradient by hand (dqnrepro.fast.backward)
            loss, q_tm1 = backward.td_loss_and_grads(
                cast(MLP, self.online),
                batch.obs,
                batch.action,
                target,
                self.loss,
                batch.weights,
                self.compute_dtype,
            )
        else:
            q_tm1 = self.online(batch.obs).gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)  # [K, B]
            loss = td_loss(q_tm1, target, self.loss, batch.weights)
            self.apply_gradient(loss)
            loss, q_tm1 = loss.detach(), q_tm1.detach()
        priority = q_tm1 - target if batch.weights is not None else None  # PER ranks by the TD error
        return UpdateStats(loss, q_tm1.mean(dim=-1), priority)

    @functools.cached_property
    def fast_backward(self) -> bool:
        return self.fast_paths and backward.supports(self.online, self.loss)
