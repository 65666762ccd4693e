"""Stacked frames kept one per slot: every sampleable transition rebuilds exactly the observations the
agent saw, across episode starts and ends, truncations, lives lost, ring wrap-around and n-step windows."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from dqnrepro.envs import final_observations
from dqnrepro.replay import PrioritizedReplay, UniformReplay

STACK, FRAME = 4, (3, 5)


class RandomFrames(gym.Env):
    """Random uint8 frames; episodes end at random (terminated) or at the time limit (truncated);
    a "life" is lost at random, which the game survives."""

    observation_space = gym.spaces.Box(0, 255, FRAME, np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.integers(0, 256, FRAME, dtype=np.uint8), {"life_lost": False}

    def step(self, action):
        frame = self.np_random.integers(0, 256, FRAME, dtype=np.uint8)
        terminated = bool(self.np_random.random() < 0.08)
        return frame, 1.0, terminated, False, {"life_lost": bool(self.np_random.random() < 0.1)}


def _envs(k):
    def make():
        env = gym.wrappers.TimeLimit(RandomFrames(), max_episode_steps=11)
        return gym.wrappers.FrameStackObservation(env, STACK, padding_type="zero")

    return gym.vector.SyncVectorEnv([make] * k, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)


def _fill(replays, steps, k=2, seed=0):
    """Feed the same real transitions to every replay; lives lost count as terminal for learning."""
    envs = _envs(k)
    obs, _ = envs.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        actions = rng.integers(0, 2, k)
        next_obs, reward, terminated, truncated, info = envs.step(actions)
        done = terminated | truncated
        learn_terminal = terminated | (info["life_lost"] & ~done)
        for replay in replays:
            replay.add(
                obs,
                actions,
                reward,
                final_observations(next_obs, done, info),
                learn_terminal,
                truncated,
                done,
            )
        obs = next_obs
    return envs


def _sampleable(replay):
    """Every slot the replay may sample, for both agents: [2, sampleable]."""
    full = replay.size == replay.capacity
    oldest = replay.pos + replay.observations.history if full else 0
    slots = (oldest + np.arange(replay.sampleable)) % replay.capacity
    return np.stack([slots, slots])


def _pair(capacity, n_step=1, cls=UniformReplay, **kw):
    shape = (STACK, *FRAME)
    whole = cls(capacity, 2, shape, torch.uint8, n_step=n_step, gamma=0.9, **kw)
    frames = cls(capacity, 2, shape, torch.uint8, n_step=n_step, gamma=0.9, frame_stack=STACK, **kw)
    return whole, frames


@pytest.mark.parametrize("n_step", [1, 3])
@pytest.mark.parametrize("steps", [9, 30, 95])  # before, at and well past the ring's wrap-around
def test_frames_rebuild_exactly_what_whole_observations_store(n_step, steps):
    whole, frames = _pair(30, n_step)
    _fill([whole, frames], steps)
    assert frames.observations.history == STACK - 1
    if steps >= 30:  # a full ring: its three oldest slots are not sampled
        assert frames.sampleable == 30 - (STACK - 1)
    indices = _sampleable(frames)
    a, b = whole.gather(indices), frames.gather(indices)
    for name in ("obs", "action", "reward", "next_obs", "terminated", "truncated", "n_steps"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None and y is None) or torch.equal(x, y), name
    if steps >= 30:  # the run had every case this store must get right
        assert frames.observations.first[:, 1:].any() and frames.observations.ended.any()
        assert frames.truncated.any() and (frames.terminated & ~frames.observations.ended).any()  # life lost


def test_sampling_skips_the_oldest_slots_of_a_full_ring():
    _, frames = _pair(20)
    _fill([frames], 57)
    drawn = frames.sample_indices(5000)
    stale = (frames.pos + np.arange(STACK - 1)) % 20
    assert not np.isin(drawn, stale).any()
    assert len(np.unique(drawn)) == 20 - (STACK - 1)


def test_prioritized_replay_never_samples_stale_slots_and_matches_whole_observations():
    whole, frames = _pair(20, cls=PrioritizedReplay)
    _fill([whole, frames], 57)
    stale = (frames.pos + np.arange(STACK - 1)) % 20
    assert not frames.tree.leaves(np.stack([stale, stale])).any()
    indices = frames.sample_indices(4000)
    assert not np.isin(indices, stale).any()
    a, b = whole.gather(indices), frames.gather(indices)
    assert torch.equal(a.obs, b.obs) and torch.equal(a.next_obs, b.next_obs)


def test_frame_memory_per_transition_and_checkpoint_round_trip():
    whole, frames = _pair(40)
    _fill([whole, frames], 70)
    per_slot = sum(t[0, 0].numel() * t.element_size() for t in frames._fields().values())
    assert per_slot == np.prod(FRAME) + 8 + 4 + 1 + 1 + 2  # one frame, action, reward, four flags
    copy = _pair(40)[1]
    copy.load_state_dict(frames.state_dict())
    indices = _sampleable(frames)
    a, b = frames.gather(indices), copy.gather(indices)
    assert torch.equal(a.obs, b.obs) and torch.equal(a.next_obs, b.next_obs)
    # dropping an agent keeps the other's stacks
    whole.keep_agents(np.array([1]))
    frames.keep_agents(np.array([1]))
    one = indices[:1]
    assert torch.equal(whole.gather(one).next_obs, frames.gather(one).next_obs)


def test_frame_stack_must_match_the_observations():
    with pytest.raises(ValueError, match="frame_stack"):
        UniformReplay(10, 1, (3, 84, 84), torch.uint8, frame_stack=4)
