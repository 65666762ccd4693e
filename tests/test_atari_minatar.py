"""Atari (Nature DQN's preprocessing) and MinAtar: real environments, real short trainings."""

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from conftest import compose_config
from dqnrepro.config import build
from dqnrepro.replay import UniformReplay
from dqnrepro.video import gif_frames


def _spec(env_option: str):
    return build(compose_config([f"env={env_option}"]), "env")


def test_atari_observations_are_nature_frames():
    spec = _spec("atari_pong")
    env = spec.make()
    assert env.observation_space.shape == (4, 84, 84) and env.observation_space.dtype == np.uint8
    assert spec.frame_stack == 4 and env.action_space.n == 6  # Pong's minimal action set
    starts = []
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        assert obs.dtype == np.uint8 and obs.shape == (4, 84, 84)
        assert not obs[:3].any() and obs[3].any()  # zero frames before the first one
        starts.append(info["episode_frame_number"])
    assert all(0 <= s <= 30 for s in starts) and len(set(starts)) > 1  # random no-op starts, up to 30
    before = info["episode_frame_number"]
    obs, *_, info = env.step(0)
    assert info["episode_frame_number"] - before == 4  # frame skip 4
    assert not obs[:2].any() and obs[2:].any()  # the stack moved on by one frame


def test_a_lost_life_is_terminal_for_learning_only():
    spec = _spec("atari_breakout")
    envs = spec.make_vector(1)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    lives_lost = 0
    for _ in range(3000):
        _, _, terminated, truncated, info = envs.step(rng.integers(0, 4, 1))
        learning = spec.learning_terminated(terminated, info)
        if info["life_lost"][0] and not (terminated | truncated)[0]:
            assert learning[0]  # terminal for the learner while the game goes on
            lives_lost += 1
        elif not (terminated | truncated)[0]:
            assert not learning[0]
        if terminated[0]:
            break
    assert terminated[0] and lives_lost == 4  # five lives: four lost mid-game, the last ends it


def test_atari_replay_keeps_one_uint8_frame_per_transition():
    replay = UniformReplay(1000, 1, (4, 84, 84), torch.uint8, frame_stack=4)
    per_transition = sum(t[0, 0].numel() * t.element_size() for t in replay._fields().values())
    assert per_transition == 84 * 84 + 8 + 4 + 4  # frame, action (int64), reward, four flags
    whole = UniformReplay(1000, 1, (4, 84, 84), torch.uint8)
    assert sum(t[0, 0].numel() * t.element_size() for t in whole._fields().values()) == 2 * 4 * 84 * 84 + 14
    # 1M transitions: ~7.1 GB rather than 56 GB for obs and next_obs stacks
    assert per_transition * 1_000_000 / 1e9 < 7.1


def test_nature_dqn_trains_a_thousand_steps_on_pong(train, client):
    # 1,200 env steps hold one whole game of Pong at seed 0 (~900 agent steps while it still explores)
    # and 101 updates from step 800: the learn path, its loss logged at step 1,000
    result = train(
        [
            "+experiment=nature_dqn",
            "budget.env_steps=1200",
            "agent.learning_starts=800",
            "exploration.warmup_steps=0",
            "exploration.decay_steps=1000",
            "replay.capacity=5000",
            "eval.episodes=1",
            "logging.train_every_env_steps=500",
            "eval.video=true",
            "eval.video_max_frames=40",
        ]
    )
    (agent,) = result.agents
    # the video shows the game's own colour screen (210x160), one frame per agent step at 60/4 fps
    video = Path(agent.checkpoint).parent / "eval_video.gif"
    assert gif_frames(video, fps=15) == 40
    with Image.open(video) as gif:
        screen = np.asarray(gif.convert("RGB"))
    assert screen.shape == (210, 160, 3) and (screen[..., 0] != screen[..., 1]).any()  # colour, not grey
    assert agent.summary["updates"] == (1200 - 800) // 4 + 1
    assert -21 <= agent.final_eval_mean <= 21 and len(agent.episode_returns) >= 1  # whole games of Pong
    metrics = client.get_run(agent.run_id).data.metrics
    assert np.isfinite(metrics["train/loss"]) and metrics["summary/env_steps"] == 1200


def test_minatar_games_have_their_shapes():
    channels_of = {"breakout": 4, "space_invaders": 6, "asterix": 4, "freeway": 7, "seaquest": 10}
    for game, channels in channels_of.items():
        spec = _spec(f"minatar_{game}")
        env = spec.make()
        obs, _ = env.reset(seed=2**40)  # larger than MinAtar's 32-bit seeds: folded
        assert obs.shape == (10, 10, channels) and obs.dtype == bool and spec.frame_stack == 0


def _random_policy_mean(spec, episodes=100):
    env, rng, returns = spec.make(), np.random.default_rng(0), []
    env.reset(seed=0)
    for _ in range(episodes):
        total, done = 0.0, False
        while not done:
            _, r, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
            total, done = total + r, terminated or truncated
        returns.append(total)
        env.reset()
    return float(np.mean(returns))


@pytest.mark.slow
def test_minatar_breakout_learns_above_random(train):
    """MinAtar's DQN with a faster schedule (Adam 1e-3, epsilon over 8k frames) on four envs per agent
    and an update per four frames, for 12k frames: both seeds' greedy returns are several times a
    uniform random policy's (~0.4). On an AMD EPYC: 3.0 and 4.5 (16k frames gave 3.2 and 4.0 in 24 s;
    an update every frame for 15k frames took 74-102 s in the suite)."""
    random_mean = _random_policy_mean(_spec("minatar_breakout"))
    result = train(
        [
            "+experiment=minatar_dqn",
            "num_seeds=2",
            "budget.env_steps=12000",
            "env.num_envs=4",
            "agent.gradient_steps=1",
            "replay.capacity=16000",
            "exploration.decay_steps=8000",
            "exploration.warmup_steps=1000",
            "agent.learning_starts=1000",
            "target_update.period=500",
            "optimizer=adam",
            "optimizer.lr=1e-3",
            "eval.episodes=20",
        ]
    )
    evals = [a.final_eval_mean for a in result.agents]
    assert 0.2 < random_mean < 0.6
    assert min(evals) > 5 * random_mean, (evals, random_mean)


@pytest.mark.slow
def test_rainbow_minatar_breakout_learns_above_random(train):
    """The rainbow_minatar preset (C51, noisy, dueling, PER, 3-step, Double) with a faster schedule
    (Adam 1e-3, target period 500) for 10k frames: both seeds well above a uniform random policy
    (~0.36). Four times it: the two seeds reach 4.4x and 4.9x on an AMD EPYC (1.6, 1.75), more on the
    Intel Xeon this was first written on; the kernels differ, so the returns do."""
    random_mean = _random_policy_mean(_spec("minatar_breakout"))
    result = train(
        [
            "+experiment=rainbow_minatar",
            "num_seeds=2",
            "budget.env_steps=10000",
            "target_update.period=500",
            "optimizer.lr=1e-3",
            "eval.episodes=20",
        ]
    )
    evals = [a.final_eval_mean for a in result.agents]
    assert min(evals) > 4 * random_mean, (evals, random_mean)
