# @package _global_
# CartPole-v1 solved fast: the corrected setup (experiment/cartpole.yaml) made cheap enough to train ten
# seeds in one process in about two minutes on 2 CPU cores.
#   python -m dqnrepro.train +experiment=cartpole_tuned num_seeds=10
# Measured here (seeds 0-9, 50k env steps each): first tuning runs (K = 10, one process) had 8 of 10
# seeds end with a greedy eval >= 475 in 156 s; `make study` on 2026-12-14 (two jobs of five agents,
# ~105 s each, in parallel) had 7 of 10 (seeds 6, 8, 9 end near 110-125), final-eval IQM 437.5.
# Variants tried on the same seeds solved 0 to 6 of 10: an update every 2 env steps (6), batch 128 (6),
# two updates per step (5), lr 1e-3 (3), gamma 0.95 (0) or 0.995 (4), MSE (3), no weight decay,
# hard target updates every 500 steps. RL Baselines3 Zoo's DQN settings for CartPole-v1 (rl_zoo3
# hyperparams/dqn.yml: lr 2.3e-3, batch 64, buffer 100k, learning_starts 1000, hard target update every
# 10 steps, 128 gradient steps every 256 steps, eps 1 -> 0.04 over 8k steps, MLP 256x256), run in
# dqnrepro on the same seeds: 5 of 10, IQM 376, 436 s wall.
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: adamw
  - override /lr_schedule: linear
  - override /env: cartpole

experiment_name: cartpole_tuned

budget:
  env_steps: 50_000
  episodes: null

network:
  hidden_sizes: [64, 64]      # 4x fewer multiply-adds per layer than 128x128

replay:
  capacity: 50_000            # transitions per agent

exploration:
  start: 1.0
  end: 0.05
  decay_steps: 10_000         # env steps
  warmup_steps: 0

target_update:
  tau: 0.005
  every_env_steps: 1

optimizer:
  lr: 5.0e-4
  amsgrad: true

lr_schedule:
  end_factor: 0.1
  total_iters: ${budget.env_steps}   # ~ the updates of the budget (one per env step after learning_starts)

agent:
  gamma: 0.99
  batch_size: 64
  learning_starts: 1_000      # env steps
  train_every: 1              # env steps: one update per env step
  gradient_steps: 1
  double_dqn: true            # van Hasselt et al. 2016
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
