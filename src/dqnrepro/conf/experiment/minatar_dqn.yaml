# @package _global_
# MinAtar's DQN (Young & Tian 2019, "MinAtar: An Atari-Inspired Testbed for Thorough and Reproducible
# Reinforcement Learning Experiments"; the authors' examples/dqn.py), on Breakout by default
# (env=minatar_space_invaders | minatar_asterix | minatar_freeway | minatar_seaquest for the others).
#   python -m dqnrepro.train +experiment=minatar_dqn                  # the paper's 5M frames
#   python -m dqnrepro.train +experiment=minatar_dqn budget.env_steps=500_000 num_seeds=5
# MinAtar has no frame skip: a frame is an agent step is an env step of this loop.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 5.0 h (python -m dqnrepro.train +experiment=minatar_dqn).
defaults:
  - override /network: minatar_cnn
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: rmsprop
  - override /env: minatar_breakout

experiment_name: minatar_dqn

budget:
  env_steps: 5_000_000        # frames
  episodes: null

replay:
  capacity: 100_000

exploration:                  # 1.0 -> 0.1 over the first 100k frames after the 5k-frame random start
  start: 1.0
  end: 0.1
  decay_steps: 100_000
  warmup_steps: 5_000

target_update:
  period: 1_000               # frames
  unit: env_steps

optimizer:                    # centered RMSProp, lr 2.5e-4, squared-gradient momentum 0.95, min
  lr: 2.5e-4                  # squared gradient 0.01 (the paper's gradient momentum 0.95 is unused
  alpha: 0.95                 # by its code's torch.optim.RMSprop call)
  eps: 0.01
  momentum: 0.0
  centered: true

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 5_000      # frames of a random policy first
  train_every: 1              # an update every frame
  gradient_steps: 1
  double_dqn: false
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: null

eval:
  episodes: 30
  epsilon: 0.0

checkpoint:
  every_env_steps: 100_000   # the 100k replay makes a checkpoint of ~0.1-0.2 GB

logging:
  train_every_env_steps: 5_000
