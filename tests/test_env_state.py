"""An env's state saved into a checkpoint and put into a fresh env continues the very same episodes."""

import io

import numpy as np
import pytest
import torch

from conftest import compose_config
from dqnrepro.config import build
from dqnrepro.envs import env_state, set_env_state


@pytest.mark.parametrize("option", ["cartpole", "minatar_breakout", "atari_pong", "atari_breakout"])
def test_a_restored_env_plays_on_identically(option):
    cfg = compose_config([f"env={option}"])
    if option.startswith("atari"):
        cfg.env.kwargs.repeat_action_probability = 0.25  # sticky actions: ALE's own RNG must come back too
    spec = build(cfg, "env")
    rng = np.random.default_rng(0)
    original = spec.make()
    original.reset(seed=3)
    for _ in range(120):  # somewhere mid-episode, after at least one reset for the short games
        _, _, terminated, truncated, _ = original.step(int(rng.integers(original.action_space.n)))
        if terminated or truncated:
            original.reset()
    buffer = io.BytesIO()
    torch.save(env_state(original), buffer)
    buffer.seek(0)
    restored = spec.make()
    restored.reset(seed=99)  # a different episode, which the saved state replaces
    set_env_state(restored, torch.load(buffer, weights_only=True))
    for _ in range(1500):
        action = int(rng.integers(original.action_space.n))
        a, b = original.step(action), restored.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        if a[2] or a[3]:  # the next episode's start comes from the restored generators too
            assert np.array_equal(original.reset()[0], restored.reset()[0])
