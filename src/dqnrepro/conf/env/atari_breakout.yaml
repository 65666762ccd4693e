# Atari Breakout through ale-py with Nature DQN's preprocessing (Mnih et al. 2015): up to 30 no-op
# starts, frame skip 4 with the max over the last two frames, 84x84 grey, a stack of 4 frames, a lost
# life terminal for learning (training only). Deterministic ALE (no sticky actions), minimal action
# set; training episodes cut at 108,000 frames (30 min at 60 Hz, the usual ALE limit; Nature capped
# evaluation episodes at 5 min = 18,000 frames). Needs the optional `atari` extra.
# success: 100 points; solved: 400 (Nature DQN's 401.2 +- 26.9).
_target_: dqnrepro.envs.AtariSpec
id: ALE/Breakout-v5
success_score: 100
solved_score: 400
max_episode_steps: null    # agent steps; null keeps ALE's own limit (max_num_frames_per_episode)
noop_max: 30
frame_skip: 4              # frames per agent step
screen_size: 84
stack: 4
terminal_on_life_loss: true
kwargs:
  repeat_action_probability: 0.0   # Machado et al. 2018 recommend 0.25 (sticky actions); Nature had none
  full_action_space: false
  max_num_frames_per_episode: 108_000
num_envs: 1            # E, the envs each agent acts in at once (budgets and periods sum them)
