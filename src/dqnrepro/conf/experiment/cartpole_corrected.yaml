# @package _global_
# CartPole-v1 with the seed paper's setup and its flaws corrected: the paper's DQN (128x128, soft
# target updates every env step, AMSGrad) with a time-limit cut bootstrapped, a replay that holds the
# whole budget and the loss and clipping fixed (shared/seed-paper.md). It solves about half of its seeds
# (docs/zoo.md); `cartpole` is the preset that solves them all, fast.
#   python -m dqnrepro.train +experiment=cartpole_corrected
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 74 s (python -m dqnrepro.train +experiment=cartpole_corrected).
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: adamw
  - override /env: cartpole

experiment_name: cartpole_corrected

budget:
  env_steps: 50_000
  episodes: null

network:
  hidden_sizes: [128, 128]

replay:
  capacity: 50_000

exploration:
  start: 1.0
  end: 0.05
  decay_steps: 10_000
  warmup_steps: 0

target_update:
  tau: 0.005
  every_env_steps: 1

optimizer:
  lr: 5.0e-4
  amsgrad: true

agent:
  gamma: 0.99
  batch_size: 128
  learning_starts: 1_000
  train_every: 1
  gradient_steps: 1
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: 10.0
