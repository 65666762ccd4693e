"""Learners: what turns a minibatch into one gradient update for all K agents of a population.

A learner is the textbook's algorithm and nothing else: ``PopulationLearner`` below declares every hook
a learner fills in or may override, each with its default; ``learners/rows.py`` (``PopulationRows``, its
base) is the population machinery every learner gets without touching it: flat weights, per-row lr
schedules and clocks, refill, checkpoint slices, and the per-agent random streams (a noisy network's
noise and any stream a learner declares).

Hooks (``PopulationLearner``):
- ``compute_grads(batch) -> UpdateStats``: the gradient of every agent's mean loss into
  ``flat_online.grad`` (``apply_gradient``), and the update's statistics;
- ``td_target(batch)``: what the prediction regresses on (DQN's r + gamma^n max_a' Q_target(s', a'));
  ``bootstrap_discount(batch)`` the factor of its bootstrapped term;
- ``q_values(outputs)``: the network's outputs -> expected Q-values (what greedy actions maximise);
- ``network_settings(**settings)``: what the network must be built with (C51's atoms, IQN's embedding);
- ``settings_advice(env_id, **settings)``: a warning about settings that suit another env family;
- ``OWN_LOSS``: the name of the learner's own loss, if the ``loss`` group does not apply;
- ``RANDOM_STREAMS``: the learner's own per-agent random streams ({checkpoint key: stream name});
  each is made from the agents' seeds, carried through refills, dropped agents and checkpoints, and
  held still for rows that sit out an update, with no line of the build or the loop naming it.

Built by ``conf/learner/<name>.yaml`` with Hydra's ``instantiate``: the loop passes the runtime facts and
the shared ``agent.*`` settings as keyword arguments (``network``, ``make_optimizer``, ``make_lr_schedule``,
``loss``, ``gamma``, ``double_dqn``, ``bootstrap_on_truncation``, ``grad_clip_value``, ``grad_clip_norm``,
``agent_streams``, ``precision``, ``fast_paths``); the YAML holds only what is the learner's own. The loop
calls ``greedy_actions(obs [K, E, *obs_shape]) -> [K, E]`` (evaluation, E episodes of each agent at
once; a noisy network with its mean weights), ``behaviour_q(obs [K, E, *obs_shape]) -> [K, E, A]`` (the
values the exploration rule acts on, fresh noise if noisy), ``take_acting_values()`` (those values' state
values, where the learner keeps them: PQN), ``update(batch, rows=None)`` and the machinery's
``keep_agents``, ``reset_row``, ``state_dict`` / ``load_state_dict`` and ``agent_state``.

A new learner is a module (here or in a plugin package) with a subclass that implements
``compute_grads``, registered with ``@register("learner")``, plus one YAML in a ``conf/learner/``
folder; the loop does not change. ``dqn.py``, ``c51.py``, ``qr.py`` and ``iqn.py`` are the examples.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, ClassVar

import torch

from dqnrepro.learners.rows import (
    COMPUTE_DTYPES,
    AgentStreams,
    LRSchedule,
    MakeLRSchedule,
    MakeOptimizer,
    PopulationRows,
    UpdateStats,
    agent_slice,
    clip_grad_norm_per_agent_,
)
from dqnrepro.losses import Loss, discount
from dqnrepro.networks import clear_noise, sample_noise
from dqnrepro.registry import declare_interface, register
from dqnrepro.replay import Batch

__all__ = [  # the machinery's names a learner or the loop uses, importable from here as before
    "COMPUTE_DTYPES",
    "AgentStreams",
    "LRSchedule",
    "MakeLRSchedule",
    "MakeOptimizer",
    "PopulationLearner",
    "UpdateStats",
    "agent_slice",
    "clip_grad_norm_per_agent_",
    "constant_lr",
    "linear_over_budget",
    "of_action",
]


def of_action(outputs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """outputs ``[K, B, A, N]`` (N atoms or quantiles per action), action ``[K, B]`` -> ``[K, B, N]``."""
    index = action.view(*action.shape, 1, 1).expand(*action.shape, 1, outputs.shape[-1])
    return outputs.gather(-2, index).squeeze(-2)


@register("lr_schedule", aliases=("dqnrepro.agent.constant_lr",))
def constant_lr(optimizer: torch.optim.Optimizer) -> None:
    """The ``lr_schedule=constant`` option: keep the optimiser's lr (no scheduler to step)."""
    return None


@register("lr_schedule")
def linear_over_budget(
    optimizer: torch.optim.Optimizer, end_factor: float = 0.0, *, total_updates: int
) -> LRSchedule:
    """The ``lr_schedule=linear_budget`` option: the lr annealed linearly from the optimiser's to
    ``end_factor`` x it over the ``total_updates`` gradient updates an agent's budget holds (PQN anneals
    to 0, Gallici et al. 2024); the loop counts them from the budget and the learning schedule."""
    if not 0.0 <= end_factor <= 1.0:
        raise ValueError(f"end_factor ({end_factor}) must be in [0, 1]")
    return torch.optim.lr_scheduler.LinearLR(optimizer, 1.0, end_factor, total_iters=total_updates)


class PopulationLearner(PopulationRows):
    """The learner's hooks, each with its default; a subclass implements ``compute_grads``."""

    OWN_LOSS: ClassVar[str | None] = None  # e.g. "quantile Huber": the loss group must stay at its default
    RANDOM_STREAMS: ClassVar[Mapping[str, str]] = {}  # e.g. IQN's {"tau_rng": "taus"}

    def __init__(
        self,
        *,
        loss: Loss,
        gamma: float,
        double_dqn: bool = False,
        bootstrap_on_truncation: bool = True,
        fast_paths: bool = True,
        make_lr_schedule: MakeLRSchedule = constant_lr,
        **population: Any,  # the machinery's (PopulationRows): network, make_optimizer, streams, ...
    ) -> None:
        super().__init__(make_lr_schedule=make_lr_schedule, **population)
        self.loss = loss
        self.gamma = gamma
        self.double_dqn = double_dqn  # a' of the target picked by the online network (van Hasselt 2016)
        self.bootstrap_on_truncation = bootstrap_on_truncation
        self.fast_paths = fast_paths  # a learner may take a fast path (dqnrepro.fast) where one exists

    # --- what the network is, and what its outputs mean
    @classmethod
    def network_settings(cls, **learner_settings: Any) -> dict[str, int]:
        """What the network must be built with for this learner: {} for one expected value per action;
        ``{"atoms": N}`` for N atoms or quantiles per action; ``{"tau_embedding_dim": n}`` for IQN's
        embedding of sampled quantile fractions. Checks the learner's settings (ValueError)."""
        return {}

    @classmethod
    def settings_advice(cls, env_id: str, **learner_settings: Any) -> str | None:
        """A warning the build prints about settings meant for another env family (None: nothing)."""
        return None

    def q_values(self, outputs: torch.Tensor) -> torch.Tensor:
        """The network's outputs -> expected Q-values ``[..., n_actions]`` (what greedy actions maximise)."""
        return outputs

    # --- the update
    def td_target(self, batch: Batch) -> torch.Tensor:
        """[K, B] (or [K, B, N] for a distribution) what Q(s, a) regresses on, held fixed."""
        raise NotImplementedError

    def compute_grads(self, batch: Batch) -> UpdateStats:
        """Fill ``flat_online.grad`` with the gradient of every agent's mean loss; returns the update's
        statistics, detached (``priority`` only when the batch carries importance weights: PER)."""
        raise NotImplementedError

    def bootstrap_discount(self, batch: Batch) -> torch.Tensor:
        """[K, B] the factor of the bootstrapped value: 0 where the episode ended, gamma^n for an n-step
        return (n of each transition), gamma otherwise."""
        discount_t = discount(self.gamma, batch.terminated, batch.truncated, self.bootstrap_on_truncation)
        if batch.n_steps is not None:  # an n-step return bootstraps gamma^n later
            discount_t = discount_t * self.gamma ** (batch.n_steps - 1).to(discount_t.dtype)
        return discount_t

    def apply_gradient(self, per_agent_loss: torch.Tensor) -> None:
        """The K losses summed, by autograd, into flat_online.grad (d loss / d theta_k: agent k's alone)."""
        grads = torch.autograd.grad(per_agent_loss.sum(), self.params)
        torch._foreach_copy_(self.grads, list(grads))

    # --- acting
    @torch.inference_mode()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``[K, E, *obs_shape]`` (E evaluation envs per agent) -> argmax actions ``[K, E]`` of the
        policy itself (a noisy network with its mean weights): evaluation, which must not draw from a
        training stream."""
        if self.noisy:
            clear_noise(self.online)
        return self.q_values(self.online(obs)).argmax(dim=-1)

    @torch.inference_mode()
    def behaviour_q(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``[K, E, *obs_shape]`` (each agent's E envs) -> the action values ``[K, E, A]`` the
        exploration rule acts on while training; a noisy network's under fresh noise (Fortunato et al.
        2018 draw it at every step; one draw for an agent's E envs)."""
        if self.noisy:
            sample_noise(self.online, self.noise_generators)
        return self.q_values(self.online(obs))

    def take_acting_values(self) -> torch.Tensor | None:
        """The state values ``[K, E]`` of the last ``behaviour_q`` call's observations, handed over once,
        where the learner keeps them to reuse as the previous step's next-state values (PQN's fast path:
        ``rollout.RolloutStore.note_acting_values``); None (the default) where it does not."""
        return None


declare_interface("learner", PopulationLearner)
declare_interface("lr_schedule", Callable)  # an lr schedule option is a factory of the optimiser (_partial_)
