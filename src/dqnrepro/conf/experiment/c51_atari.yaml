# @package _global_
# C51 (Bellemare, Dabney & Munos 2017, "A Distributional Perspective on RL") on an Atari game: Nature
# DQN's network and schedule (experiment/nature_dqn.yaml) with the paper's changes (sec. 5): 51 atoms
# on [-10, 10], Adam lr 2.5e-4 with eps 0.01 / 32, epsilon 0.01 at the end of its decay. Counts in agent
# steps (4 frames each). Dopamine's c51.gin also starts learning after 20k steps and copies the target
# every 8k; here the paper's DQN values (50k, 10k).
#   python -m dqnrepro.train +experiment=c51_atari device=cuda
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 208.2 h (python -m dqnrepro.train +experiment=c51_atari).
defaults:
  - override /network: nature_cnn
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: sign
  - override /loss: huber             # unused: C51's loss is its own cross-entropy
  - override /optimizer: adam
  - override /learner: c51
  - override /env: atari_pong

experiment_name: c51_atari

budget:
  env_steps: 50_000_000
  episodes: null

learner:
  num_atoms: 51
  v_min: -10.0
  v_max: 10.0

replay:
  capacity: 1_000_000

exploration:
  start: 1.0
  end: 0.01                   # sec. 5: "epsilon = 0.01" (DQN's 0.1)
  decay_steps: 1_000_000
  warmup_steps: 50_000

target_update:
  period: 10_000
  unit: env_steps

optimizer:
  lr: 2.5e-4                  # sec. 5: Adam, lr 0.00025
  eps: 3.125e-4               # sec. 5: eps_ADAM = 0.01 / 32

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 50_000
  train_every: 4
  gradient_steps: 1
  double_dqn: false
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: null

eval:
  episodes: 30
  epsilon: 0.001              # Dopamine's evaluation epsilon for its distributional agents

checkpoint:
  every_env_steps: 500_000

logging:
  train_every_env_steps: 10_000
