"""TD targets and regression losses as small pure functions (rlax's naming: ``q_tm1``, ``r_t``, ...).

Termination is carried as ``discount_t = 0``. Shapes are ``[..., B]`` for per-transition values and
``[..., B, A]`` for Q-values over actions; the leading axes (agents) pass through untouched.
"""

from __future__ import annotations

from typing import Protocol

import torch


class Loss(Protocol):
    def __call__(self, q_tm1: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Element-wise loss, same shape as ``q_tm1``."""
        ...

    def value_and_grad(self, q_tm1: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The element-wise loss and its derivative with respect to ``q_tm1`` (for the manual backward)."""
        ...


def discount(
    gamma: float, terminated: torch.Tensor, truncated: torch.Tensor, bootstrap_on_truncation: bool = True
) -> torch.Tensor:
    """Per-transition discount: 0 where bootstrapping ends, ``gamma`` elsewhere.

    A time-limit truncation is not the end of the MDP, so it bootstraps from the true final state
    (Pardo et al. 2018). ``bootstrap_on_truncation=False`` reproduces the common flaw of treating
    it as terminal (the seed paper's code does).
    """
    ends = terminated if bootstrap_on_truncation else terminated | truncated
    return gamma * (~ends).to(torch.float32)


def q_learning_target(r_t: torch.Tensor, discount_t: torch.Tensor, q_t: torch.Tensor) -> torch.Tensor:
    """DQN (Mnih et al. 2015): r_t + discount_t * max_a q_t[a], with q_t from the target network."""
    if q_t.shape[:-1] != r_t.shape or discount_t.shape != r_t.shape:
        raise ValueError(
            f"shape mismatch: r_t {tuple(r_t.shape)}, discount_t {tuple(discount_t.shape)}, "
            f"q_t {tuple(q_t.shape)}"
        )
    return r_t + discount_t * q_t.max(dim=-1).values


def double_q_learning_target(
    r_t: torch.Tensor, discount_t: torch.Tensor, q_t_value: torch.Tensor, q_t_selector: torch.Tensor
) -> torch.Tensor:
    """Double DQN (van Hasselt, Guez & Silver 2016): the online net picks argmax_a, the target values it."""
    if q_t_value.shape != q_t_selector.shape:
        raise ValueError(
            f"shape mismatch: q_t_value {tuple(q_t_value.shape)}, q_t_selector {tuple(q_t_selector.shape)}"
        )
    best = q_t_selector.argmax(dim=-1, keepdim=True)
    return q_learning_target(r_t, discount_t, q_t_value.gather(-1, best))


class HuberLoss:
    """Huber loss with threshold ``delta`` (delta = 1 is DQN's TD-error clipping to [-1, 1], smooth L1)."""

    def __init__(self, delta: float = 1.0) -> None:
        if delta <= 0:
            raise ValueError(f"delta ({delta}) must be > 0")
        self.delta = float(delta)

    def __call__(self, q_tm1: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.huber_loss(q_tm1, target, reduction="none", delta=self.delta)

    def value_and_grad(self, q_tm1: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        error = q_tm1 - target
        grad = error.clamp(-self.delta, self.delta)
        # grad * (error - grad / 2): 0.5 error^2 inside [-delta, delta], delta (|error| - delta / 2) outside
        return grad * (error - 0.5 * grad), grad


class MSELoss:
    """Squared TD error (q - target)^2, as CleanRL and SB3 use it."""

    def __call__(self, q_tm1: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.mse_loss(q_tm1, target, reduction="none")

    def value_and_grad(self, q_tm1: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        error = q_tm1 - target
        return error * error, 2.0 * error
