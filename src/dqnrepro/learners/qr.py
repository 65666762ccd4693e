"""QR-DQN (Dabney, Rowland, Bellemare & Munos 2018, "Distributional Reinforcement Learning with
Quantile Regression"): each action's return distribution as ``num_quantiles`` values theta_i at the
fixed fractions tau_hat_i = (2i + 1) / 2N; the target is r + discount * theta_j(s', a*), a* the best
action by the mean of its quantiles (by the online network with ``agent.double_dqn``), the loss the
quantile Huber loss with ``kappa`` (``losses.quantile_huber_loss``). Prioritized replay ranks
transitions by that loss (as Dopamine does for its distributional agents).

``conf/learner/qr.yaml``. The loss is the learner's own: a non-default ``loss`` group is refused.
"""

from __future__ import annotations

from typing import Any

import torch

from dqnrepro.learners import PopulationLearner, UpdateStats, of_action
from dqnrepro.losses import quantile_huber_loss, quantile_midpoints
from dqnrepro.registry import register
from dqnrepro.replay import Batch


def check_quantiles(num_quantiles: int, kappa: float) -> None:
    if int(num_quantiles) < 1:
        raise ValueError(f"num_quantiles ({num_quantiles}) must be >= 1")
    if float(kappa) < 0:
        raise ValueError(f"kappa ({kappa}) must be >= 0 (0: the plain quantile loss)")


@register("learner")
class QRLearner(PopulationLearner):
    """Quantile regression Q-learning for a population (network outputs: quantiles ``[K, B, A, N]``)."""

    OWN_LOSS = "quantile Huber"

    def __init__(self, *, num_quantiles: int = 200, kappa: float = 1.0, **shared: Any) -> None:
        check_quantiles(num_quantiles, kappa)
        super().__init__(**shared)
        self.kappa = float(kappa)
        self.taus = quantile_midpoints(int(num_quantiles), self.flat_online.device)

    @classmethod
    def network_settings(cls, **settings: Any) -> dict[str, int]:
        num_quantiles = settings.get("num_quantiles", 200)
        check_quantiles(num_quantiles, settings.get("kappa", 1.0))
        return {"atoms": int(num_quantiles)}

    def q_values(self, outputs: torch.Tensor) -> torch.Tensor:
        return outputs.mean(dim=-1)

    def target_quantiles(self, batch: Batch) -> torch.Tensor:
        """[K, B, N]: r + discount * theta_j(s', a*)."""
        with torch.no_grad():
            quantiles_t = self.target(batch.next_obs)  # [K, B, A, N]
            selector = self.q_values(self.online(batch.next_obs) if self.double_dqn else quantiles_t)
            best = of_action(quantiles_t, selector.argmax(dim=-1))
            return batch.reward.unsqueeze(-1) + self.bootstrap_discount(batch).unsqueeze(-1) * best

    def compute_grads(self, batch: Batch) -> UpdateStats:
        target = self.target_quantiles(batch)
        quantiles = of_action(self.online(batch.obs), batch.action)  # [K, B, N]
        loss = quantile_huber_loss(quantiles, target, self.taus, self.kappa)  # [K, B]
        weighted = loss * batch.weights if batch.weights is not None else loss
        per_agent_loss = weighted.mean(dim=-1)
        self.apply_gradient(per_agent_loss)
        with torch.no_grad():
            q_mean = quantiles.mean(dim=-1).mean(dim=-1)
            spread = (quantiles[..., -1] - quantiles[..., 0]).mean(dim=-1)  # outermost quantiles' gap
        priority = loss.detach() if batch.weights is not None else None
        return UpdateStats(per_agent_loss.detach(), q_mean, priority, {"quantile_spread": spread})
