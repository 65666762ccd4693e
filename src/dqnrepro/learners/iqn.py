"""IQN (Dabney, Ostrovski, Silver & Munos 2018, "Implicit Quantile Networks for Distributional
Reinforcement Learning"): the network maps a state and a quantile fraction tau ~ U(0, 1) to each
action's tau-quantile of the return, Z_tau(s, a) (the torso's features times a cosine embedding of tau,
``networks.quantile_values``). Per update, each transition draws ``num_tau_samples`` fractions for the
prediction, ``num_tau_prime_samples`` for the target r + discount * Z_tau'(s', a*) and
``num_quantile_samples`` to choose a* (the mean of those quantiles, by the online network with
``agent.double_dqn``, else by the target network); the loss is the quantile Huber loss with ``kappa``
(``losses.quantile_huber_loss``, summed over the prediction's fractions, averaged over the target's).
Prioritized replay ranks transitions by that loss.

Random streams: every fraction an agent draws comes from its own ``taus`` stream (its checkpoint holds
the stream's state), so an agent's taus do not depend on K. Acting during training samples
``num_quantile_samples`` fractions per step, as the paper does; evaluation instead uses the
``num_quantile_samples`` fixed midpoints (2i + 1) / 2N, a deterministic estimate of the mean that draws
from no training stream. Names follow Dopamine (the population's K is taken); ``conf/learner/iqn.yaml``.
"""

from __future__ import annotations

from typing import Any

import torch

from dqnrepro.learners import PopulationLearner, UpdateStats, of_action
from dqnrepro.losses import quantile_huber_loss, quantile_midpoints
from dqnrepro.networks import clear_noise, quantile_values, sample_noise
from dqnrepro.registry import register
from dqnrepro.replay import Batch

SAMPLE_COUNTS = ("num_tau_samples", "num_tau_prime_samples", "num_quantile_samples", "quantile_embedding_dim")


def check_samples(**settings: Any) -> None:
    for key in SAMPLE_COUNTS:
        if key in settings and int(settings[key]) < 1:
            raise ValueError(f"{key} ({settings[key]}) must be >= 1")
    if float(settings.get("kappa", 1.0)) < 0:
        raise ValueError(f"kappa ({settings['kappa']}) must be >= 0 (0: the plain quantile loss)")


@register("learner")
class IQNLearner(PopulationLearner):
    """Implicit quantile Q-learning for a population (network: ``quantile_values``, ``[K, B, A, T]``)."""

    OWN_LOSS = "quantile Huber"
    RANDOM_STREAMS = {"tau_rng": "taus"}  # each agent's sampled fractions, from its own stream

    def __init__(
        self,
        *,
        num_tau_samples: int = 64,
        num_tau_prime_samples: int = 64,
        num_quantile_samples: int = 32,
        quantile_embedding_dim: int = 64,
        kappa: float = 1.0,
        **shared: Any,
    ) -> None:
        check_samples(
            num_tau_samples=num_tau_samples,
            num_tau_prime_samples=num_tau_prime_samples,
            num_quantile_samples=num_quantile_samples,
            quantile_embedding_dim=quantile_embedding_dim,
            kappa=kappa,
        )
        super().__init__(**shared)
        if getattr(self.online, "tau_embedding_dim", 0) != int(quantile_embedding_dim):
            raise ValueError("the network was not built with IQN's tau embedding (tau_embedding_dim)")
        self.num_tau_samples = int(num_tau_samples)
        self.num_tau_prime_samples = int(num_tau_prime_samples)
        self.num_quantile_samples = int(num_quantile_samples)
        self.kappa = float(kappa)
        self.eval_taus = quantile_midpoints(self.num_quantile_samples, self.flat_online.device)

    @classmethod
    def network_settings(cls, **settings: Any) -> dict[str, int]:
        check_samples(**settings)
        return {"tau_embedding_dim": int(settings.get("quantile_embedding_dim", 64))}

    def q_values(self, outputs: torch.Tensor) -> torch.Tensor:
        return outputs.mean(dim=-1)  # [..., A, T] -> the mean over the sampled fractions

    def sample_taus(self, batch_size: int, count: int) -> torch.Tensor:
        """[K, batch_size, count] fractions ~ U(0, 1), agent k's from its own stream."""
        taus = torch.stack([torch.rand(batch_size * count, generator=g) for g in self.streams["tau_rng"]])
        return taus.view(-1, batch_size, count).to(self.flat_online.device)

    @torch.inference_mode()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        if self.noisy:
            clear_noise(self.online)
        taus = self.eval_taus.expand(self.num_agents, obs.shape[1], -1)
        return self.q_values(quantile_values(self.online, obs, taus)).argmax(dim=-1)

    @torch.inference_mode()
    def behaviour_q(self, obs: torch.Tensor) -> torch.Tensor:
        if self.noisy:
            sample_noise(self.online, self.noise_generators)
        taus = self.sample_taus(obs.shape[1], self.num_quantile_samples)  # fresh fractions for each env
        return self.q_values(quantile_values(self.online, obs, taus))

    def target_quantiles(
        self, batch: Batch, taus_prime: torch.Tensor, taus_select: torch.Tensor
    ) -> torch.Tensor:
        """[K, B, N']: r + discount * Z_tau'_j(s', a*)."""
        with torch.no_grad():
            target: Any = self.target  # an MLP or ConvQNetwork built with IQN's tau embedding
            psi_next = target.features(batch.next_obs)  # the target torso runs once per update
            quantiles_t = quantile_values(self.target, batch.next_obs, taus_prime, psi_next)  # [K, B, A, N']
            if self.double_dqn:  # the online network picks a*
                chooser = quantile_values(self.online, batch.next_obs, taus_select)
            else:  # the target picks a* too, from the same features psi(s')
                chooser = quantile_values(self.target, batch.next_obs, taus_select, psi_next)
            best = self.q_values(chooser).argmax(dim=-1)
            return batch.reward.unsqueeze(-1) + self.bootstrap_discount(batch).unsqueeze(-1) * of_action(
                quantiles_t, best
            )

    def compute_grads(self, batch: Batch) -> UpdateStats:
        size = batch.reward.shape[1]
        taus = self.sample_taus(size, self.num_tau_samples)  # drawn in this order: the prediction's,
        taus_prime = self.sample_taus(size, self.num_tau_prime_samples)  # the target's,
        taus_select = self.sample_taus(size, self.num_quantile_samples)  # the next action's
        target = self.target_quantiles(batch, taus_prime, taus_select)
        quantiles = of_action(quantile_values(self.online, batch.obs, taus), batch.action)  # [K, B, N]
        loss = quantile_huber_loss(quantiles, target, taus, self.kappa)  # [K, B]
        weighted = loss * batch.weights if batch.weights is not None else loss
        per_agent_loss = weighted.mean(dim=-1)
        self.apply_gradient(per_agent_loss)
        q_mean = quantiles.detach().mean(dim=-1).mean(dim=-1)
        priority = loss.detach() if batch.weights is not None else None
        return UpdateStats(per_agent_loss.detach(), q_mean, priority)
