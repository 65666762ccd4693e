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
    """E evaluation envs and one RNG per agent, kept across calls so every evaluation is reproducible.

    ``envs`` holds agent k's E envs at ``k * E ... k * E + E - 1`` (``eval.envs``; E = len(envs) / K),
    ``env_seeds`` one first-reset seed for each. An agent's E envs play its episodes at once, one
    forward of the network per step for all of them: env i plays episodes i, i + E, i + 2E, ... (a fixed
    share, so the returns, reported in episode order, do not depend on which env finishes first).
    """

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
        if len(self.envs) % len(self.rngs) or len(env_seeds) != len(self.envs):
            raise ValueError(
                f"{len(self.envs)} eval envs, {len(env_seeds)} seeds for {len(self.rngs)} agents"
            )
        self.envs_per_agent = len(self.envs) // len(self.rngs)
        self._next_seed: list[int | None] = list(env_seeds)  # seed each env on its first reset only
        self.obs_shape = tuple(obs_shape)
        self.obs_dtype = obs_dtype
        self.device = device
        # frames of the recorded episodes of the last run(): agent -> one list of frames per episode
        self.recorded: dict[int, list[list[np.ndarray]]] = {}
        self.env_steps = 0  # every run's env steps so far, all agents' (what a pilot's timing divides by)

    def env_of(self, agent: int) -> gym.Env:
        """Agent ``agent``'s first evaluation env (the one its recorded episodes' look is read from)."""
        return self.envs[agent * self.envs_per_agent]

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

    def _reset(self, e: int) -> np.ndarray:
        obs, _ = self.envs[e].reset(seed=self._next_seed[e])
        self._next_seed[e] = None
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
        of the learner); returns their episode returns by agent, in episode order. The first ``record``
        episodes of each are rendered into ``self.recorded`` (at most ``max_frames`` frames each, the
        first included), each frame scaled down to at most ``max_width`` pixels wide when rendered."""
        self.recorded = {k: [] for k in agents} if record else {}
        if episodes == 0:
            return {k: np.zeros(0) for k in agents}
        E, row = self.envs_per_agent, dict(zip(agents, rows, strict=True))
        share = [episodes // E + (i < episodes % E) for i in range(E)]  # env i's episodes
        played = np.zeros(len(self.envs), dtype=np.int64)  # each env's episodes so far in this run
        episode_return = np.zeros(len(self.envs))
        returns: dict[int, dict[int, float]] = {k: {} for k in agents}  # by episode index
        frames: dict[tuple[int, int], list[np.ndarray]] = {}  # (agent, episode index) -> its frames
        net_obs = np.zeros((learner.num_agents, E, *self.obs_shape), dtype=self.obs_dtype)

        def render(k: int, i: int) -> None:
            index = i + int(played[k * E + i]) * E
            if index < record:
                video = frames.setdefault((k, index), [])
                if len(video) < max_frames:
                    video.append(as_frame(self.envs[k * E + i].render(), max_width))  # type: ignore[arg-type]

        playing = {k: [i for i in range(E) if share[i]] for k in agents}  # each agent's envs still playing
        for k, envs in playing.items():
            for i in envs:
                net_obs[row[k], i] = self._reset(k * E + i)
                render(k, i)
        n_actions = int(self.envs[0].action_space.n)  # type: ignore[attr-defined]
        while any(playing.values()):
            greedy = learner.greedy_actions(torch.as_tensor(net_obs, device=self.device)).cpu().numpy()
            for k, envs in playing.items():
                actions = epsilon_greedy(greedy[row[k], envs], epsilon, n_actions, [self.rngs[k]])
                still = []
                for i, action in zip(envs, actions, strict=True):
                    e = k * E + i
                    o, r, terminated, truncated, _ = self.envs[e].step(int(action))
                    self.env_steps += 1
                    episode_return[e] += float(r)
                    render(k, i)
                    if terminated or truncated:
                        returns[k][i + int(played[e]) * E] = episode_return[e]
                        episode_return[e], played[e] = 0.0, played[e] + 1
                        if played[e] >= share[i]:
                            continue
                        o = self._reset(e)
                        render(k, i)
                    net_obs[row[k], i] = o
                    still.append(i)
                playing[k] = still
        if record:
            self.recorded = {
                k: [frames[k, j] for j in sorted(returns[k]) if (k, j) in frames] for k in agents
            }
        return {k: np.asarray([returns[k][j] for j in sorted(returns[k])]) for k in agents}
