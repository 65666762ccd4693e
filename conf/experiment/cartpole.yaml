# @package _global_
# CartPole-v1, every seed solved, fast: the project's CartPole preset by core-seconds per solved seed.
# DRAFT: the search's first trial; the search is still running.
#   python -m dqnrepro.train +experiment=cartpole
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber          # unused: C51's loss is its own cross-entropy
  - override /optimizer: adamw
  - override /learner: c51_cartpole          # 51 atoms on [0, 100] (Bellemare et al. 2017)
  - override /env: cartpole

experiment_name: cartpole

env:
  num_envs: 8

budget:
  env_steps: 50_000
  episodes: null
  stop_when_solved: true

eval:
  every_env_steps: 5_000

network:
  hidden_sizes: [128, 128]
  dueling: true

replay:
  capacity: 50_000
  n_step: 3

exploration:
  start: 1.0
  end: 0.01
  decay_steps: 1_000
  warmup_steps: 0

target_update:
  tau: 0.27485
  every_env_steps: 1

optimizer:
  lr: 6.34e-3
  amsgrad: true

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 250
  train_every: 1
  gradient_steps: 4
  double_dqn: false
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
