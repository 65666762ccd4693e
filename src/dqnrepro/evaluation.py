"""Evaluation of a population's policies on separate environments (greedy, or a small eval epsilon).

With ``record`` > 0 the first ``record`` episodes of each agent are also rendered, frame by frame
(the envs were made with ``render_mode="rgb_array"``); rendering reads the env's state and changes
nothing the agent sees or does.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch

from dqnrepro.envs import env_state, set_env_state
from dqnrepro.exploration import epsilon_greedy
from dqnrepro.learners import PopulationLearner
from dqnrepro.video import as_frame


class Evaluator:
    """One evaluation env and one RNG per agent, kept across calls so every evaluation is reproducible."""

    def __init__(
        self,
        envs: Sequence[gym.Env],
        env_seeds: Sequence[int],
        rngs: Sequence[np.random.Generator],
        obs_shape: Sequence[int],
        obs_dtype: np.dtype,
        device: torch.device,
    ) -> None:
        self.envs = list(envs)
        self.rngs = list(rngs)
        self._next_seed: list[int | None] = list(env_seeds)  # seed each env on its first reset only
        self.obs_shape = tuple(obs_shape)
        self.obs_dtype = obs_dtype
        self.device = device
        # frames of the recorded episodes of the last run(): agent -> one list of frames per episode
        self.recorded: dict[int, list[list[np.ndarray]]] = {}
        self.env_steps = 0  # every run's env steps so far, all agents' (what a pilot's timing divides by)

    def state_dict(self) -> dict:
        return {
            "envs": [env_state(env) for env in self.envs],
            "rngs": [rng.bit_generator.state for rng in self.rngs],
            "next_seed": list(self._next_seed),
        }

    def load_state_dict(self, state: dict) -> None:
        for env, saved in zip(self.envs, state["envs"], strict=True):
            set_env_state(env, saved)
        for rng, saved in zip(self.rngs, state["rngs"], strict=True):
            rng.bit_generator.state = saved
        self._next_seed = list(state["next_seed"])

    def _reset(self, k: int) -> np.ndarray:
        obs, _ = self.envs[k].reset(seed=self._next_seed[k])
        self._next_seed[k] = None
        return obs

    def run(
        self,
        learner: PopulationLearner,
        agents: Sequence[int],
        rows: Sequence[int],
        episodes: int,
        epsilon: float,
        record: int = 0,
        max_frames: int = 0,
        max_width: int | None = None,
    ) -> dict[int, np.ndarray]:
        """Play ``episodes`` episodes with each agent in ``agents`` (agent ``agents[i]`` is row ``rows[i]``
        of the learner); returns their episode returns by agent. The first ``record`` episodes of each
        are rendered into ``self.recorded`` (at most ``max_frames`` frames each, the first included),
        each frame scaled down to at most ``max_width`` pixels wide as soon as it is rendered."""
        returns: dict[int, list[float]] = {k: [] for k in agents}
        self.recorded = {k: [] for k in agents} if record else {}
        if episodes == 0:
            return {k: np.zeros(0) for k in agents}
        row = dict(zip(agents, rows, strict=True))
        net_obs = np.zeros((learner.num_agents, *self.obs_shape), dtype=self.obs_dtype)  # one row per agent
        episode_return = np.zeros(len(self.envs))
        playing = list(agents)

        def render(k: int, first: bool) -> None:
            videos = self.recorded.get(k)
            if videos is None or (first and len(videos) >= record):
                return
            if first:
                videos.append([])
            if len(videos[-1]) < max_frames and len(returns[k]) < record:
                videos[-1].append(as_frame(self.envs[k].render(), max_width))  # type: ignore[arg-type]

        for k in playing:
            net_obs[row[k]] = self._reset(k)
            render(k, first=True)
        n_actions = int(self.envs[0].action_space.n)  # type: ignore[attr-defined]
        while playing:
            greedy = learner.greedy_actions(torch.as_tensor(net_obs, device=self.device)).cpu().numpy()
            still = []
            for k in playing:
                action = epsilon_greedy(greedy[row[k] : row[k] + 1], epsilon, n_actions, [self.rngs[k]])[0]
                o, r, terminated, truncated, _ = self.envs[k].step(int(action))
                self.env_steps += 1
                episode_return[k] += float(r)
                render(k, first=False)
                if terminated or truncated:
                    returns[k].append(episode_return[k])
                    episode_return[k] = 0.0
                    if len(returns[k]) >= episodes:
                        continue
                    o = self._reset(k)
                    render(k, first=True)
                net_obs[row[k]] = o
                still.append(k)
            playing = still
        return {k: np.asarray(v) for k, v in returns.items()}
