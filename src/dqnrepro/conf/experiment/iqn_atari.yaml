# @package _global_
# IQN (Dabney, Ostrovski, Silver & Munos 2018, "Implicit Quantile Networks for Distributional RL") on an
# Atari game: QR-DQN's schedule (Nature DQN's, with Adam lr 5e-5, eps 0.01 / 32 and epsilon 0.01) and
# the paper's IQN settings: N = N' = 64 sampled fractions, K = 32 to act, a 64-cosine embedding, kappa 1.
# Counts in agent steps. Dopamine's implicit_quantile.gin differs: 3-step returns, prioritized replay,
# 20k steps before learning and a target period of 8,000; here the paper's 1-step returns and uniform
# replay. Written from the papers as recalled and REFERENCES.md, not checked against a copy this round.
#   python -m dqnrepro.train +experiment=iqn_atari device=cuda
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 2093.5 h (python -m dqnrepro.train +experiment=iqn_atari).
defaults:
  - override /network: nature_cnn
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: sign
  - override /loss: huber             # unused: IQN's loss is its own quantile Huber loss
  - override /optimizer: adam
  - override /learner: iqn
  - override /env: atari_pong

experiment_name: iqn_atari

budget:
  env_steps: 50_000_000
  episodes: null

learner:
  num_tau_samples: 64         # N (sec. 4: N = N' = 64 ...)
  num_tau_prime_samples: 64   # N'
  num_quantile_samples: 32    # ... and K = 32 to act
  quantile_embedding_dim: 64  # n = 64 cosines
  kappa: 1.0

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
  lr: 5.0e-5                  # as QR-DQN: Adam, lr 0.00005
  eps: 3.125e-4               # eps_ADAM = 0.01 / 32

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
