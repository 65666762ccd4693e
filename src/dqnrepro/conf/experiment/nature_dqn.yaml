# @package _global_
# Nature DQN (Mnih et al. 2015, "Human-level control through deep reinforcement learning"), Extended
# Data Table 1, on an Atari game (Pong by default; env=atari_breakout or env.id=ALE/<Game>-v5 for others).
#   python -m dqnrepro.train +experiment=nature_dqn                  # the paper's 50M steps
#   python -m dqnrepro.train +experiment=nature_dqn budget.env_steps=250_000 device=cuda
# Units: every count here is in agent steps (env steps of this loop; one agent step = 4 emulator
# frames). The table says "frames", but its counts are the agent steps of DeepMind's released code
# (50M of them are 200M emulator frames = 38.6 days at 60 Hz, the paper's "around 38 days of game
# experience"); Dopamine reads them the same way. CleanRL reads the budget and epsilon decay as
# emulator frames (4x fewer steps) instead.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 247.5 h (python -m dqnrepro.train +experiment=nature_dqn).
defaults:
  - override /network: nature_cnn
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: sign       # rewards clipped to {-1, 0, +1}
  - override /loss: huber             # TD error clipped to [-1, 1] = Huber's gradient
  - override /optimizer: rmsprop
  - override /env: atari_pong

experiment_name: nature_dqn

budget:
  env_steps: 50_000_000       # agent steps (200M emulator frames)
  episodes: null

replay:
  capacity: 1_000_000         # transitions, kept as one uint8 84x84 frame each (~7 GB per agent)

exploration:                  # 1.0 -> 0.1 over 1M agent steps, after the random-policy replay start
  start: 1.0
  end: 0.1
  decay_steps: 1_000_000
  warmup_steps: 50_000

target_update:
  period: 10_000              # the table's "10,000 parameter updates"; DeepMind's code counts agent steps
  unit: env_steps

optimizer:                    # RMSProp lr 2.5e-4, gradient and squared-gradient momentum 0.95, min
  lr: 2.5e-4                  # squared gradient 0.01 (centered RMSProp with eps 0.01, as ports do)
  alpha: 0.95
  eps: 0.01
  momentum: 0.0
  centered: true

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 50_000     # agent steps of a uniform random policy before learning
  train_every: 4              # one update every 4 actions
  gradient_steps: 1
  double_dqn: false
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: null        # Nature clips the TD error (Huber), not the gradient

eval:
  episodes: 30                # the paper's 30 evaluation episodes, epsilon 0.05, random no-op starts
  epsilon: 0.05

checkpoint:
  every_env_steps: 500_000   # a 1M-transition replay makes a 7.1 GB checkpoint (27 s to write here)

logging:
  train_every_env_steps: 10_000
