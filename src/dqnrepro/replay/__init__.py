"""Replay memories for a population of K agents.

Interface: ``add(obs, action, reward, next_obs, terminated, truncated)`` stores one transition per
env of every agent (numpy arrays ``[K * E, ...]``, agent k's E envs at ``k * E ...``);
``sample(batch_size, rows)`` returns a ``Batch`` of tensors ``[K, B, ...]`` on the replay's device
(``rows``: only those rows draw; the others get placeholder transitions and their generators do not
move); ``state_dict()`` / ``load_state_dict()`` for checkpoints. A replay memory is learned from by
``collectors.ReplayCollector`` (the class's ``collector``), on ``agent.*``'s schedule; the family's
interface (``TransitionStore``) is what every store shares, a rollout store too.

A refilling population hands a row to a new agent mid-job (``reset_row``): the row keeps the shared
write pointer but remembers where its agent's ring starts (``offsets``) and how many transitions it
has written (``row_sizes``), so its slots are the agent's own ring rotated, and it samples exactly the
transitions it would have sampled alone.

``terminated`` and ``truncated`` are stored apart: the learner decides whether a time-limit cut ends
bootstrapping (it should not, except in the paper's faithful preset). ``episode_end`` (default:
terminated or truncated) is where the environment's own episode ended; it differs from ``terminated``
when a lost life counts as terminal for learning while the game goes on (Atari).

With E envs per agent (``env.num_envs``) each env keeps its own stretch of its agent's ring,
interleaved: an ``add`` writes the E slots ``pos ... pos + E - 1``, so env e's consecutive steps lie E
slots apart. An n-step window, a frame stack and an episode's end follow that stride and never mix two
envs' steps; the sampler draws over all the agent's slots, whichever env wrote them. Capacities are in
transitions (a multiple of E); ``pos``, ``size`` and ``written`` count slots.

Observations are kept by an observation store: whole (``obs`` and ``next_obs`` per slot), or, for
stacked frames (Atari), one frame per slot from which the stacks are rebuilt (``StackedFrames``).

The package (this module gives every name below, as ``dqnrepro.replay.<name>``, the names configs and
callers know):
- ``interface.py``: the family's interface, ``Batch``, ``TransitionStore``, ``ReplayMemory``;
- ``observations.py``: how observations are kept, ``WholeObservations``, ``StackedFrames``;
- ``uniform.py``: ``UniformReplay``;
- ``prioritized.py``: ``SumTree``, ``PrioritizedReplay``.
"""

from __future__ import annotations

from dqnrepro.replay.interface import Batch, ReplayMemory, TransitionStore
from dqnrepro.replay.observations import StackedFrames, WholeObservations
from dqnrepro.replay.prioritized import PrioritizedReplay, SumTree
from dqnrepro.replay.uniform import UniformReplay

__all__ = [
    "Batch",
    "PrioritizedReplay",
    "ReplayMemory",
    "StackedFrames",
    "SumTree",
    "TransitionStore",
    "UniformReplay",
    "WholeObservations",
]
