"""TD targets and regression losses as small pure functions (rlax's naming: ``q_tm1``, ``r_t``, ...).

Termination is carried as ``discount_t = 0``. Shapes are ``[..., B]`` for per-transition values and
``[..., B, A]`` for Q-values over actions; the leading axes (agents) pass through untouched.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import nn

from dqnrepro.registry import declare_interface, register


@runtime_checkable
class Loss(Protocol):
    def __call__(self, q_tm1: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Element-wise loss, same shape as ``q_tm1``."""
        ...

    def value_and_grad(self, q_tm1: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The element-wise loss and its derivative with respect to ``q_tm1`` (for the manual backward)."""
        ...


declare_interface("loss", Loss)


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


@register("loss")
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


@register("loss")
class MSELoss:
    """Squared TD error (q - target)^2, as CleanRL and SB3 use it."""

    def __call__(self, q_tm1: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.mse_loss(q_tm1, target, reduction="none")

    def value_and_grad(self, q_tm1: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        error = q_tm1 - target
        return error * error, 2.0 * error


# --- distributional targets and losses (``[..., N]``: atoms or quantiles last)
def categorical_projection(
    support: torch.Tensor, probs_t: torch.Tensor, r_t: torch.Tensor, discount_t: torch.Tensor
) -> torch.Tensor:
    """C51's target (Bellemare, Dabney & Munos 2017, Algorithm 1): the distribution of r + discount * Z,
    Z on ``support`` [N] with ``probs_t`` [..., N], projected back onto ``support``.

    Each shifted atom Tz_j = clamp(r + discount z_j, v_min, v_max) sits at b_j = (Tz_j - v_min) / dz
    between atoms l = floor(b_j) and u = ceil(b_j) and gives them p_j (u - b_j) and p_j (b_j - l); an atom
    landing exactly on one (l = u) gives it all of p_j. discount 0 (the end of an episode) puts all
    the mass at r.
    """
    if (
        probs_t.shape[:-1] != r_t.shape
        or discount_t.shape != r_t.shape
        or probs_t.shape[-1] != support.numel()
    ):
        raise ValueError(
            f"shape mismatch: probs_t {tuple(probs_t.shape)}, r_t {tuple(r_t.shape)}, "
            f"discount_t {tuple(discount_t.shape)}, support {tuple(support.shape)}"
        )
    num_atoms = support.numel()
    v_min, v_max = float(support[0]), float(support[-1])
    delta_z = (v_max - v_min) / (num_atoms - 1)
    shifted = (r_t.unsqueeze(-1) + discount_t.unsqueeze(-1) * support).clamp(v_min, v_max)
    b = (shifted - v_min) / delta_z
    lower, upper = b.floor(), b.ceil()
    on_atom = (lower == upper).to(probs_t.dtype)
    lower_mass = probs_t * (upper - b + on_atom)  # l = u: the whole p_j, once
    upper_mass = probs_t * (b - lower)
    projected = torch.zeros_like(probs_t)
    projected.scatter_add_(-1, lower.long().clamp_(0, num_atoms - 1), lower_mass)
    projected.scatter_add_(-1, upper.long().clamp_(0, num_atoms - 1), upper_mass)
    return projected


def quantile_midpoints(num_quantiles: int, device: torch.device | None = None) -> torch.Tensor:
    """QR-DQN's fixed quantile fractions tau_hat_i = (2i + 1) / (2N), i = 0..N-1 (Dabney et al. 2018a)."""
    return (2 * torch.arange(num_quantiles, device=device, dtype=torch.float32) + 1) / (2 * num_quantiles)


def quantile_huber_loss(
    quantiles: torch.Tensor, target: torch.Tensor, taus: torch.Tensor, kappa: float = 1.0
) -> torch.Tensor:
    """The quantile Huber loss of QR-DQN and IQN (Dabney et al. 2018a eq. 10; 2018b eq. 3), per sample:
    sum_i mean_j rho^kappa_{tau_i}(T_j - theta_i) with rho^kappa_tau(u) = |tau - 1{u < 0}| L_kappa(u) / kappa
    (L_kappa the Huber loss; kappa = 0: |u|, plain quantile regression).

    quantiles ``[..., N]`` (theta_i at fractions ``taus``, ``[..., N]`` or ``[N]``), target ``[..., M]``
    (the target's samples T_j, held fixed) -> ``[...]``.
    """
    if kappa < 0:
        raise ValueError(f"kappa ({kappa}) must be >= 0")
    # the pairs u_ij = T_j - theta_i as two broadcast views [..., N, M]; torch's fused Huber kernel
    # (forward and backward in one pass each) is several times faster than the formula written out
    theta = quantiles.unsqueeze(-1).expand(*quantiles.shape, target.shape[-1])
    samples = target.unsqueeze(-2).expand_as(theta)
    if kappa == 0:
        scaled = nn.functional.l1_loss(theta, samples, reduction="none")
    else:
        scaled = nn.functional.huber_loss(theta, samples, reduction="none", delta=kappa) / kappa
    weight = (taus.unsqueeze(-1) - (samples < theta).to(theta.dtype)).abs()  # |tau - 1{u < 0}|
    return (weight * scaled).mean(dim=-1).sum(dim=-1)
