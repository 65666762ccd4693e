# @package _global_
# QR-DQN-1 (Dabney, Rowland, Bellemare & Munos 2018, "Distributional RL with Quantile Regression") on an
# Atari game: Nature DQN's network and schedule with the paper's changes (sec. 5): 200 quantiles, the
# quantile Huber loss with kappa 1, Adam lr 5e-5 with eps 0.01 / 32, epsilon 0.01. Counts in agent steps.
# Dopamine's quantile.gin differs: 3-step returns and prioritized replay; here the paper's 1-step
# returns and uniform replay.
#   python -m dqnrepro.train +experiment=qr_atari device=cuda
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 339.6 h (python -m dqnrepro.train +experiment=qr_atari).
defaults:
  - override /network: nature_cnn
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: sign
  - override /loss: huber             # unused: QR-DQN's loss is its own quantile Huber loss
  - override /optimizer: adam
  - override /learner: qr
  - override /env: atari_pong

experiment_name: qr_atari

budget:
  env_steps: 50_000_000
  episodes: null

learner:
  num_quantiles: 200          # sec. 5: N = 200
  kappa: 1.0                  # QR-DQN-1

replay:
  capacity: 1_000_000

exploration:
  start: 1.0
  end: 0.01
  decay_steps: 1_000_000
  warmup_steps: 50_000

target_update:
  period: 10_000
  unit: env_steps

optimizer:
  lr: 5.0e-5                  # sec. 5: Adam, lr 0.00005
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
  epsilon: 0.001

checkpoint:
  every_env_steps: 500_000

logging:
  train_every_env_steps: 10_000
