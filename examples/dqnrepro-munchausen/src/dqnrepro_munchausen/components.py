"""The plugin's components, registered with dqnrepro when its entry point imports this module.

- ``MunchausenLearner`` (``learner=munchausen``): Munchausen-DQN, Vieillard, Pietquin & Geist 2020,
  "Munchausen Reinforcement Learning": DQN's regression on a target that adds the scaled log-policy of
  the action taken, with a soft (entropy-regularised) bootstrap.
- ``ApeXEpsilons`` (``exploration=apex``): Ape-X's fixed ladder of epsilons across an agent's envs,
  Horgan et al. 2018, "Distributed Prioritized Experience Replay": env i of E explores with
  epsilon_i = base ** (1 + alpha * i / (E - 1)) (base 0.4, alpha 7), so some envs nearly act greedily
  and some nearly at random, with no schedule over time.
- ``Chain-v0`` (``env=chain``): a chain of states where stepping forward pays only at the far end and
  stepping back pays a little at once (Strens 2000's chain, with Gymnasium's API): a small exploration
  test.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from dqnrepro.learners.dqn import DQNLearner
from dqnrepro.registry import register
from dqnrepro.replay import Batch

CHAIN_ID = "dqnrepro_munchausen/Chain-v0"


def scaled_log_policy(q: torch.Tensor, tau: float) -> torch.Tensor:
    """tau * log softmax(q / tau) over the last axis, computed stably:
    q - max q - tau * log sum_a exp((q_a - max q) / tau)."""
    advantage = q - q.max(dim=-1, keepdim=True).values
    return advantage - tau * torch.logsumexp(advantage / tau, dim=-1, keepdim=True)


def munchausen_target(
    r_t: torch.Tensor,
    discount_t: torch.Tensor,
    q_tm1: torch.Tensor,
    a_tm1: torch.Tensor,
    q_t: torch.Tensor,
    alpha: float,
    tau: float,
    l0: float,
) -> torch.Tensor:
    """The M-DQN target y = r + alpha * clip(tau log pi(a|s), l0, 0)
    + discount * sum_a' pi(a'|s') (q(s', a') - tau log pi(a'|s')), pi = softmax(q / tau), with the
    target network's values at s (``q_tm1`` [K, B, A]) and s' (``q_t`` [K, B, A])."""
    log_pi_tm1 = scaled_log_policy(q_tm1, tau).gather(-1, a_tm1.unsqueeze(-1)).squeeze(-1)
    bonus = alpha * log_pi_tm1.clamp(min=l0, max=0.0)
    log_pi_t = scaled_log_policy(q_t, tau)
    soft_value = (torch.softmax(q_t / tau, dim=-1) * (q_t - log_pi_t)).sum(dim=-1)
    return r_t + bonus + discount_t * soft_value


@register("learner")
class MunchausenLearner(DQNLearner):
    """DQN with the Munchausen target (alpha 0.9, tau 0.03, l0 -1: the paper's values)."""

    def __init__(self, *, alpha: float = 0.9, tau: float = 0.03, l0: float = -1.0, **shared: Any) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha ({alpha}) must be in [0, 1]")
        if not tau > 0.0:
            raise ValueError(f"tau ({tau}) must be > 0 (the entropy temperature)")
        if not l0 < 0.0:
            raise ValueError(f"l0 ({l0}) must be < 0 (the lower clip of the log-policy)")
        super().__init__(**shared)
        self.alpha, self.tau, self.l0 = float(alpha), float(tau), float(l0)

    def td_target(self, batch: Batch) -> torch.Tensor:
        with torch.no_grad():
            return munchausen_target(
                batch.reward,
                self.bootstrap_discount(batch),
                self.target(batch.obs),
                batch.action,
                self.target(batch.next_obs),
                self.alpha,
                self.tau,
                self.l0,
            )


def apex_epsilons(num_envs: int, base: float, alpha: float) -> np.ndarray:
    """[E] epsilon_i = base ** (1 + alpha * i / (E - 1)); one env explores with ``base``."""
    if num_envs == 1:
        return np.array([base])
    return base ** (1.0 + alpha * np.arange(num_envs) / (num_envs - 1))


@register("exploration")
class ApeXEpsilons:
    """Epsilon-greedy with each env of an agent on its own rung of Ape-X's ladder of epsilons."""

    logged_as, shown_as = "epsilon_base", "eps0"

    def __init__(self, base: float = 0.4, alpha: float = 7.0) -> None:
        if not 0.0 <= base <= 1.0:
            raise ValueError(f"base ({base}) must be a probability in [0, 1]")
        if alpha < 0.0:
            raise ValueError(f"alpha ({alpha}) must be >= 0")
        self.base, self.alpha = float(base), float(alpha)

    def schedule(self, env_step: int) -> float:
        return self.base  # the ladder stays where it is: no schedule over time

    def select(self, q: torch.Tensor, values: list[float], rngs: list[np.random.Generator]) -> np.ndarray:
        """Agent k's E actions: env i's greedy action, or with probability epsilon_i a uniform one
        (two draws per env from the agent's own generator: a uniform, then the random action)."""
        actions = q.argmax(dim=-1).cpu().numpy()  # [K, E]
        n_actions = q.shape[-1]
        for rng, base, row in zip(rngs, values, actions, strict=True):
            epsilons = apex_epsilons(row.size, base, self.alpha)
            explore = rng.random(row.size) < epsilons
            random_actions = rng.integers(n_actions, size=row.size)
            row[explore] = random_actions[explore]
        return actions


class Chain(gym.Env):
    """``length`` states in a row, the agent at the first. Action 1 steps forward (reward 0; at the last
    state 1, staying there); action 0 goes back to the first state with reward 0.2. With probability
    ``slip`` the other action happens. Observations: the one-hot state."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, length: int = 5, slip: float = 0.1) -> None:
        self.length, self.slip = int(length), float(slip)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (self.length,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.state = 0

    def _obs(self) -> np.ndarray:
        obs = np.zeros(self.length, dtype=np.float32)
        obs[self.state] = 1.0
        return obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.state = 0
        return self._obs(), {}

    def step(self, action: int):
        forward = bool(action) != bool(self.np_random.random() < self.slip)
        if forward:
            self.state = min(self.state + 1, self.length - 1)
            reward = 1.0 if self.state == self.length - 1 else 0.0
        else:
            self.state, reward = 0, 0.2
        return self._obs(), reward, False, False, {}


if CHAIN_ID not in gym.registry:
    gym.register(CHAIN_ID, entry_point=Chain, max_episode_steps=100)
