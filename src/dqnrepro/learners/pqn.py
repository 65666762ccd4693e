"""PQN (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning", arXiv 2407.04811):
Q-learning from the last rollout of many envs, with no replay memory and no target network. Each
rollout's Q(lambda) returns are computed backwards over it with the network as it is before the
rollout's learning phase (``q_lambda_returns``), then regressed on in several epochs of minibatches;
LayerNorm in the network (``network.layer_norm``) keeps that stable without a target network.

``conf/learner/pqn.yaml`` (its one setting: ``q_lambda``); it learns from ``replay=rollout``
(``rollout.RolloutStore``: ``num_steps``, ``update_epochs``, ``num_minibatches``); the loss (MSE in
the paper) is the ``loss`` group's, epsilon-greedy exploration the ``exploration`` group's.
"""

from __future__ import annotations

from typing import Any

import torch

from dqnrepro.learners import PopulationLearner, UpdateStats
from dqnrepro.learners.dqn import td_loss
from dqnrepro.losses import discount
from dqnrepro.networks import clear_noise
from dqnrepro.registry import register
from dqnrepro.replay import Batch
from dqnrepro.rollout import ActedValues, Rollout


def q_lambda_returns(
    reward: torch.Tensor,
    discount_t: torch.Tensor,
    next_value: torch.Tensor,
    episode_end: torch.Tensor,
    q_lambda: float,
) -> torch.Tensor:
    """The Q(lambda) return of every step of a rollout, ``[K, T, E]`` like each input, backwards:

        G_t = r_t + d_t * ((1 - lambda) * V_t + lambda * G_{t+1})

    with V_t = max_a Q(s_{t+1}, a) the value of the step's next state and d_t its discount (0 where
    the episode terminated; gamma otherwise, a time-limit cut included unless told not to bootstrap),
    except where the chain of returns stops, at the rollout's last step and where the env's episode
    ended (the next step belongs to another episode): there G_t = r_t + d_t * V_t. lambda = 0 is the
    one-step target r_t + d_t * V_t everywhere; lambda = 1 the discounted sum of rewards to the end of
    the episode or of the rollout, bootstrapped there.
    """
    returns = torch.empty_like(reward)
    last = reward.shape[1] - 1
    returns[:, last] = reward[:, last] + discount_t[:, last] * next_value[:, last]
    for t in range(last - 1, -1, -1):
        mixed = (1.0 - q_lambda) * next_value[:, t] + q_lambda * returns[:, t + 1]
        bootstrap = torch.where(episode_end[:, t], next_value[:, t], mixed)
        returns[:, t] = reward[:, t] + discount_t[:, t] * bootstrap
    return returns


@register("learner")
class PQNLearner(PopulationLearner):
    """Q(lambda) regression over each rollout, for a population (no target network is read)."""

    def __init__(self, q_lambda: float = 0.65, **shared: Any) -> None:
        self.network_settings(q_lambda)
        super().__init__(**shared)
        self.q_lambda = float(q_lambda)
        # The fast path (fast_paths=true) keeps each acting step's state values for the rollout's targets:
        # a rollout's network is the one that acted on it, so V(s') was computed when s' was acted on.
        # Not for a noisy network, which acts under noise and targets with its mean weights.
        self.keeps_acting_values = self.fast_paths and not self.noisy
        self._acting_values: torch.Tensor | None = None

    @classmethod
    def network_settings(cls, q_lambda: float = 0.65, **_: Any) -> dict[str, int]:
        """One value per action, as DQN's; checks ``q_lambda`` before anything is built."""
        if not 0.0 <= q_lambda <= 1.0:
            raise ValueError(f"q_lambda ({q_lambda}) must be in [0, 1]")
        return {}

    @torch.inference_mode()
    def behaviour_q(self, obs: torch.Tensor) -> torch.Tensor:
        q = super().behaviour_q(obs)
        if self.keeps_acting_values:
            self._acting_values = q.amax(dim=-1)  # [K, E]
        return q

    def take_acting_values(self) -> torch.Tensor | None:
        values, self._acting_values = self._acting_values, None
        return values

    @torch.no_grad()
    def rollout_targets(self, rollout: Rollout, acted: ActedValues | None = None) -> torch.Tensor:
        """The rollout's Q(lambda) returns ``[K, T, E]``, every next state's value from the online
        network (a noisy network with its mean weights): in one pass over the rollout, or, given the
        values its steps were acted on with (``acted``), a pass over only the next states no step acted
        on: each episode's last, and the rollout's last step's."""
        K, T, E = rollout.reward.shape
        if self.noisy:
            clear_noise(self.online)
        if acted is None:
            next_obs = rollout.next_obs.reshape(K, T * E, *rollout.next_obs.shape[3:])
            next_value = self.q_values(self.online(next_obs)).amax(dim=-1).view(K, T, E)
        else:
            next_value = acted.values.clone()
            fresh = ~acted.known[:, None].expand(T, E) | rollout.episode_end.any(dim=0)  # [T, E]
            next_value[:, fresh] = self.q_values(self.online(rollout.next_obs[:, fresh])).amax(dim=-1)
        discount_t = discount(self.gamma, rollout.terminated, rollout.truncated, self.bootstrap_on_truncation)
        return q_lambda_returns(rollout.reward, discount_t, next_value, rollout.episode_end, self.q_lambda)

    def compute_grads(self, batch: Batch) -> UpdateStats:
        """Fill the gradient of every agent's mean loss(Q(s, a) - G) over its minibatch."""
        if batch.target is None:
            raise ValueError("PQN learns from a rollout's minibatches (replay=rollout), which carry targets")
        q_tm1 = self.online(batch.obs).gather(-1, batch.action.unsqueeze(-1)).squeeze(-1)  # [K, B]
        loss = td_loss(q_tm1, batch.target, self.loss, None)
        self.apply_gradient(loss)
        return UpdateStats(loss.detach(), q_tm1.detach().mean(dim=-1))
