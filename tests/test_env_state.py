"""An env's state saved into a checkpoint and put into a fresh env continues the very same episodes, for
every env option (a plugin's too), whatever its observation space flattens from; an env whose state no
checkpoint can keep is refused by name before any run starts."""

import io

import gymnasium as gym
import numpy as np
import pytest
import torch
from test_refill import _finish, _same_outputs, _train, _wait_for_glob

from conftest import compose_config, options
from dqnrepro.build import check_env_state
from dqnrepro.config import ConfigError, build
from dqnrepro.envs import (
    EnvSpec,
    StateByReplay,
    _plain,
    _unplain,
    env_state,
    flat_observations,
    set_env_state,
)


def _saved_and_restored(original: gym.Env, fresh: gym.Env) -> gym.Env:
    buffer = io.BytesIO()
    torch.save(env_state(original), buffer)
    buffer.seek(0)
    fresh.reset(seed=99)  # a different episode, which the saved state replaces
    set_env_state(fresh, torch.load(buffer, weights_only=True))
    return fresh


@pytest.mark.parametrize("option", options("env"))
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
    restored = _saved_and_restored(original, spec.make())
    for _ in range(1500):
        action = int(rng.integers(original.action_space.n))
        a, b = original.step(action), restored.step(action)
        assert np.array_equal(a[0], b[0]) and a[1:4] == b[1:4]
        if a[2] or a[3]:  # the next episode's start comes from the restored generators too
            assert np.array_equal(original.reset()[0], restored.reset()[0])


def test_an_env_with_state_no_checkpoint_keeps_is_kept_by_replaying_its_episode():
    # LunarLander's Box2D world is no tensor: the episode is replayed from its reset (the test above plays on)
    env = EnvSpec("LunarLander-v3", success_score=200, solved_score=200).make()
    assert isinstance(env, StateByReplay)
    env.reset(seed=5)
    for _ in range(30):
        env.step(1)
    state = env_state(env)[0]["__replay__"]
    assert state["seed"] == 5 and state["actions"].tolist() == [1] * 30
    never_reset = EnvSpec("LunarLander-v3", success_score=200, solved_score=200).make()  # an evaluation env's
    fresh = EnvSpec("LunarLander-v3", success_score=200, solved_score=200).make()
    set_env_state(fresh, env_state(never_reset))  # nothing to replay: it stays as made
    assert fresh.actions == [] and fresh.at_reset == []


@pytest.mark.parametrize(
    "space,observation,flat",
    [
        (gym.spaces.Discrete(4), 2, [0, 0, 1, 0]),  # one-hot
        (gym.spaces.Discrete(3, start=5), 6, [0, 1, 0]),  # counted from its start
        (gym.spaces.MultiDiscrete([3, 2]), np.array([2, 0]), [0, 0, 1, 1, 0]),  # one-hots side by side
        (gym.spaces.MultiBinary([2, 2]), np.array([[1, 0], [0, 1]], dtype=np.int8), [1, 0, 0, 1]),
    ],
)
def test_a_discrete_observation_is_seen_as_a_flat_float_vector(space, observation, flat):
    env = _Fixed(space, observation)
    wrapped = flat_observations("DqnreproTest/Fixed", env)
    obs, _ = wrapped.reset(seed=0)
    assert obs.dtype == np.float32 and obs.tolist() == flat
    assert wrapped.observation_space == gym.spaces.Box(0, 1, (len(flat),), np.float32)


def test_a_box_of_any_dtype_is_observed_as_it_is():
    env = _Fixed(gym.spaces.Box(0, 9, (3,), np.int64), np.array([1, 2, 3]))
    assert flat_observations("DqnreproTest/Fixed", env) is env  # no wrapper: every Box env as before


def test_dict_and_tuple_observations_are_refused_by_name():
    with pytest.raises(
        ConfigError, match=r"env\.id \('Blackjack-v1'\) has observation space Tuple\(.*Register an env"
    ):
        EnvSpec("Blackjack-v1", success_score=1, solved_score=0).make()
    env = _Fixed(gym.spaces.Dict({"a": gym.spaces.Discrete(2)}), {"a": 0})
    with pytest.raises(ConfigError, match=r"observation space Dict\("):
        flat_observations("DqnreproTest/Fixed", env)


@pytest.mark.parametrize(
    "array",
    [
        np.array([[b"S", b"F"], [b"H", b"G"]], dtype="|S1"),  # FrozenLake's and Taxi's maps
        np.array(["left", "right"]),
        np.array(["2026-12-25", "2026-12-26"], dtype="datetime64[D]"),
        np.zeros((0, 2), dtype="|S3"),
    ],
)
def test_an_array_of_any_plain_dtype_survives_a_weights_only_checkpoint(array):
    buffer = io.BytesIO()
    torch.save(_plain(array, 0), buffer)
    buffer.seek(0)
    back = _unplain(torch.load(buffer, weights_only=True), None)
    assert back.dtype == array.dtype and back.shape == array.shape and np.array_equal(back, array)


def test_a_table_keyed_by_ints_survives_a_checkpoint():
    table = {0: {1: [(1.0, 3, -1.0, False)]}, 7: {0: []}}
    assert _unplain(_plain(table, 0), None) == table


def test_state_that_appears_after_the_constructor_and_no_checkpoint_keeps_is_refused_by_name():
    env = _Fixed(gym.spaces.Discrete(2), 0, engine_at_reset=True)
    with pytest.raises(ConfigError, match=r"_Fixed\.engine \(_Engine\), which a checkpoint cannot keep"):
        check_env_state(env)


@pytest.mark.parametrize("option", ["taxi", "frozenlake"])
def test_a_discrete_env_trains_with_dqn_and_resumes_exactly_after_sigterm(tmp_path, option):
    args = [
        "+experiment=cartpole_corrected",
        f"env={option}",
        "budget.env_steps=900",
        "agent.learning_starts=150",
    ]
    args += ["eval.episodes=1", "logging.progress=false", "checkpoint.every_env_steps=300"]
    args += [f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}"]
    _finish(_train([*args, f"output_dir={tmp_path / 'whole'}"], tmp_path))
    stopped = _train([*args, f"output_dir={tmp_path / 'cut'}"], tmp_path)
    _wait_for_glob(tmp_path / "cut", "checkpoint.pt", stopped)
    stopped.send_signal(15)  # SIGTERM
    _finish(stopped, expect=128 + 15)
    out = _finish(_train([*args, f"resume={tmp_path / 'cut' / 'checkpoint.pt'}"], tmp_path))
    assert "resumed" in out
    _same_outputs(tmp_path / "whole", tmp_path / "cut", [0])


class _Engine:
    """An object of no plain type, as a physics engine's handle would be."""


class _Fixed(gym.Env):
    """One fixed observation of ``space``; with ``engine_at_reset`` an unkeepable handle made at reset."""

    def __init__(self, space: gym.Space, observation, engine_at_reset: bool = False) -> None:
        self.observation_space, self.action_space = space, gym.spaces.Discrete(2)
        self.observation, self.engine_at_reset, self.engine = observation, engine_at_reset, None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if self.engine_at_reset:
            self.engine = _Engine()
        return self.observation, {}

    def step(self, action):
        return self.observation, 0.0, False, False, {}
