"""Prioritized replay: a uniform ring sampled in proportion to each transition's priority.

Interface: ``SumTree`` (K sum trees in one array: ``total``, ``leaves``, ``update``, ``find``) and
``PrioritizedReplay`` (``replay=prioritized``; registered as ``dqnrepro.replay.PrioritizedReplay``, the
name configs and settings hashes know it by): ``UniformReplay``'s storage with one sum tree per agent,
``beta`` / ``row_beta`` (the importance-sampling exponent, annealed on each row's own clock),
``importance_weights`` and ``update_priorities`` from the learner's TD errors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from dqnrepro.registry import register
from dqnrepro.replay.interface import Batch
from dqnrepro.replay.uniform import UniformReplay


class SumTree:
    """K sum trees of ``capacity`` leaves each, in one array ``[K, 2 * size]`` (size: a power of two):
    node 1 is a tree's root, node i's children are 2i and 2i + 1, leaf j is node size + j."""

    def __init__(self, num_trees: int, capacity: int) -> None:
        self.depth = max(1, math.ceil(math.log2(capacity)))
        self.size = 1 << self.depth
        self.nodes = np.zeros((num_trees, 2 * self.size))
        self._rows = np.arange(num_trees)[:, None]

    def total(self) -> np.ndarray:
        return self.nodes[:, 1]

    def leaves(self, leaves: np.ndarray) -> np.ndarray:
        return self.nodes[self._rows, leaves + self.size]

    def update(self, leaves: np.ndarray, values: np.ndarray, trees: np.ndarray | None = None) -> None:
        """Set leaves ``[K, M]`` to ``values``, then recompute their ancestors (repeated leaves are fine);
        ``trees``: only these trees, ``leaves`` and ``values`` then ``[len(trees), M]``."""
        rows = self._rows if trees is None else np.asarray(trees).reshape(-1, 1)
        node = leaves + self.size
        self.nodes[rows, node] = values
        for _ in range(self.depth):
            node = node // 2
            self.nodes[rows, node] = self.nodes[rows, 2 * node] + self.nodes[rows, 2 * node + 1]

    def find(self, prefix: np.ndarray) -> np.ndarray:
        """Per tree, the leaf where the running sum of leaves passes ``prefix`` ``[K, B]``."""
        node = np.ones(prefix.shape, dtype=np.int64)
        prefix = prefix.copy()
        for _ in range(self.depth):
            left = self.nodes[self._rows, 2 * node]
            right = prefix >= left
            prefix -= left * right
            node = 2 * node + right
        return node - self.size


@register("replay", name="dqnrepro.replay.PrioritizedReplay")
class PrioritizedReplay(UniformReplay):
    """Proportional prioritized replay (Schaul, Quan, Antonoglou & Silver 2016, "Prioritized Experience
    Replay"): transition i is sampled with probability p_i^alpha / sum_j p_j^alpha, p_i = |TD error| + eps
    (new transitions get the largest priority seen so far), and its loss is weighted by the importance-
    sampling weight (N P(i))^-beta / max_j w_j over the minibatch, beta annealed linearly from
    ``beta_start`` to 1 over ``beta_steps`` env steps. One sum tree per agent; stratified sampling
    (one draw per 1/B of the total), each agent from its own generator.
    """

    def __init__(
        self,
        capacity: int,
        num_agents: int = 1,
        obs_shape: Sequence[int] = (1,),
        obs_dtype: torch.dtype = torch.float32,
        device: str | torch.device = "cpu",
        sample_generators: Sequence[np.random.Generator] | None = None,
        n_step: int = 1,
        gamma: float = 0.99,
        frame_stack: int = 0,
        envs_per_agent: int = 1,
        alpha: float = 0.6,
        beta_start: float = 0.4,
        beta_steps: int = 100_000,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(
            capacity,
            num_agents,
            obs_shape,
            obs_dtype,
            device,
            sample_generators,
            n_step,
            gamma,
            frame_stack,
            envs_per_agent,
        )
        if alpha < 0:
            raise ValueError(f"alpha ({alpha}) must be >= 0 (0: uniform sampling)")
        if not 0.0 <= beta_start <= 1.0:
            raise ValueError(f"beta_start ({beta_start}) must be in [0, 1]")
        if int(beta_steps) < 1:
            raise ValueError(f"beta_steps ({beta_steps}) must be >= 1 env steps")
        if eps <= 0:
            raise ValueError(f"eps ({eps}) must be > 0")
        self.alpha, self.beta_start, self.beta_steps, self.eps = alpha, beta_start, int(beta_steps), eps
        self.tree = SumTree(num_agents, self.capacity)
        self.max_priority = np.ones(num_agents)
        self.env_steps = 0  # env steps of each agent (E per add() call)

    @property
    def beta(self) -> float:
        return self.beta_start + (1.0 - self.beta_start) * min(1.0, self.env_steps / self.beta_steps)

    def row_beta(self, row: int) -> float:
        """beta on row ``row``'s own clock (its agent's env steps)."""
        steps = self.written - int(self.starts[row])
        return self.beta_start + (1.0 - self.beta_start) * min(1.0, steps / self.beta_steps)

    def _local(self, slots: np.ndarray) -> np.ndarray:
        """Physical slots ``[K, M]`` -> each row's own ring positions (the sum trees are kept in those,
        so a row's tree is exactly the one its agent would have alone)."""
        return (slots - self.offsets[:, None]) % self.capacity

    def add(self, obs, action, reward, next_obs, terminated, truncated, episode_end=None) -> None:
        E = self.envs_per_agent
        slots = self._local(np.broadcast_to(self.pos + np.arange(E), (self.num_agents, E)))
        super().add(obs, action, reward, next_obs, terminated, truncated, episode_end)
        self.tree.update(slots, np.broadcast_to(self.max_priority[:, None] ** self.alpha, slots.shape))
        history = self.history
        if history:  # in a row whose own ring is full, the oldest slots lost part of their frame stack
            full = np.flatnonzero(self.row_sizes() == self.capacity)
            if full.size:
                oldest = (self.pos + np.arange(history) - self.offsets[full, None]) % self.capacity
                self.tree.update(oldest, np.zeros(oldest.shape), trees=full)
        self.env_steps += E

    def sample_indices(self, batch_size: int, rows: np.ndarray | None = None) -> np.ndarray:
        """Physical slots ``[K, B]``; ``self._sampled_local`` keeps the same draws in ring positions."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay memory")
        # rows that do not learn now keep their generators still (prefix 0: leaf 0, never used)
        chosen = np.arange(self.num_agents) if rows is None else rows
        u = np.stack([self.rngs[r].random(batch_size) for r in chosen.tolist()])
        prefix = np.zeros((self.num_agents, batch_size))
        prefix[chosen] = (np.arange(batch_size) + u) / batch_size * self.tree.total()[chosen, None]
        # (float round-off at the very end of a tree: never past the row's last stored slot)
        local = np.minimum(self.tree.find(prefix), np.maximum(self.row_sizes(), 1)[:, None] - 1)
        self._sampled_local = local
        return (local + self.offsets[:, None]) % self.capacity

    def importance_weights(self, indices: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """(N P(i))^-beta for the sampled ring positions ``[K, B]``, divided by each agent's largest in
        the batch, each row on its own clock (N: its transitions; beta: at its agent's env steps). Rows
        that share beta are computed together."""
        chosen = np.arange(self.num_agents) if rows is None else rows
        weights = np.ones(indices.shape)  # rows that do not learn now: unused
        probs = self.tree.leaves(indices) / self.tree.total()[:, None]
        sizes, betas = self.row_sizes(), [self.row_beta(r) for r in chosen.tolist()]
        for beta in dict.fromkeys(betas):
            group = chosen[[b == beta for b in betas]]
            row = (sizes[group, None] * probs[group]) ** -beta
            weights[group] = row / row.max(axis=1, keepdims=True)
        return weights

    def sample(self, batch_size: int, rows: np.ndarray | None = None) -> Batch:
        indices = self.sample_indices(batch_size, rows)
        local = self._sampled_local
        weights = self.importance_weights(local, rows)
        return self.gather(indices)._replace(
            weights=torch.as_tensor(weights, dtype=torch.float32, device=self.device), indices=local
        )

    def update_priorities(
        self, batch: Batch, priority: torch.Tensor | None, rows: np.ndarray | None = None
    ) -> None:
        """New priorities of the sampled ring positions, for every row or only ``rows``."""
        if batch.indices is None or priority is None:
            return
        new = priority.detach().abs().cpu().double().numpy() + self.eps
        if rows is None:
            self.tree.update(batch.indices, new**self.alpha)
            self.max_priority = np.maximum(self.max_priority, new.max(axis=1))
            return
        self.tree.update(batch.indices[rows], new[rows] ** self.alpha, trees=rows)
        self.max_priority[rows] = np.maximum(self.max_priority[rows], new[rows].max(axis=1))

    def reset_row(self, row: int, sample_generator: np.random.Generator) -> None:
        super().reset_row(row, sample_generator)
        self.tree.nodes[row] = 0.0
        self.max_priority[row] = 1.0

    def keep_agents(self, index: np.ndarray) -> None:
        super().keep_agents(index)
        self.tree.nodes, self.tree._rows = self.tree.nodes[index], np.arange(len(index))[:, None]
        self.max_priority = self.max_priority[index]

    def state_dict(self) -> dict:
        return {
            **super().state_dict(),
            "priorities": torch.from_numpy(self.tree.nodes.copy()),
            "max_priority": torch.from_numpy(self.max_priority.copy()),
            "env_steps": self.env_steps,
        }

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.tree.nodes = state["priorities"].numpy().copy()
        self.max_priority = state["max_priority"].numpy().copy()
        self.env_steps = int(state["env_steps"])
