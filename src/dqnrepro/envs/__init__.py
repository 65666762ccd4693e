"""Environments: a Gymnasium env spec per option, and a vector env of ``num_envs`` copies per agent.

Interface: ``EnvSpec.make_vector(num_agents)`` -> a Gymnasium vector env of ``num_agents * num_envs``
envs, agent k's E envs at ``k * E ... k * E + E - 1`` (``env_seeds`` seeds them from the agent's env
stream), with same-step autoreset, so the true final observation of every episode reaches the replay
(``info["final_obs"]``), whose envs ``step_only_active`` makes skip agents that are not training;
``EnvSpec.make(render_mode)`` -> one env, for evaluation (``"rgb_array"`` when its episodes are
recorded; ``video_fps`` -> their frame rate); ``frame_stack`` -> how many frames each observation
stacks (0: none; the replay then keeps one frame per transition); ``learning_terminated(terminated,
info)`` -> what the learner treats as terminal (Atari: also a lost life, in training only).

Options: Gymnasium's classic control and toy text (``EnvSpec``), MinAtar (``MinAtarSpec``, optional
extra ``minatar``) and Atari through ale-py with Nature DQN's preprocessing (``AtariSpec``, extra
``atari``). Any observation that flattens to a vector is seen as one (``flat_observations``: Discrete as
a one-hot, MultiDiscrete, MultiBinary; a Box of any dtype as it is); Dict and Tuple are refused by name.
An env's state goes into a checkpoint as tensors and plain values (``env_state``); one that holds what
cannot be (a physics engine's world) is kept by replaying its episode (``StateByReplay``).

The package (this module gives every name below, as ``dqnrepro.envs.<name>``, the names configs and
callers know):
- ``specs.py``: the options, ``EnvSpec``, ``MinAtarSpec``, ``AtariSpec`` (and ``Seed32``);
- ``wrappers.py``: ``LifeLossSignal``, ``StepsWhileActive``, ``step_only_active``, ``flat_observations``,
  ``FLATTENED``, ``check_spaces``, ``final_observations``;
- ``episode_state.py``: an env's state for checkpoints, ``env_state``, ``set_env_state``,
  ``unkept_state``, ``StateByReplay``;
- ``env_error.py``: ``EnvError``.
"""

from __future__ import annotations

from dqnrepro.envs.env_error import EnvError
from dqnrepro.envs.episode_state import StateByReplay, env_state, set_env_state, unkept_state
from dqnrepro.envs.episode_state import _plain as _plain  # the checkpoint's encoding, which tests read
from dqnrepro.envs.episode_state import _unplain as _unplain
from dqnrepro.envs.specs import AtariSpec, EnvSpec, MinAtarSpec, Seed32
from dqnrepro.envs.specs import _require_package as _require_package  # a helper, never a component
from dqnrepro.envs.wrappers import (
    FLATTENED,
    LifeLossSignal,
    StepsWhileActive,
    check_spaces,
    final_observations,
    flat_observations,
    step_only_active,
)

__all__ = [
    "FLATTENED",
    "AtariSpec",
    "EnvError",
    "EnvSpec",
    "LifeLossSignal",
    "MinAtarSpec",
    "Seed32",
    "StateByReplay",
    "StepsWhileActive",
    "check_spaces",
    "env_state",
    "final_observations",
    "flat_observations",
    "set_env_state",
    "step_only_active",
    "unkept_state",
]
