# @package _global_
# MountainCar-v0 (drive an underpowered car up the right hill; -1 per step, 200 steps at most; solved:
# greedy eval >= -110, Gymnasium's reward_threshold), 120k env steps: RL Zoo's tuned DQN settings for it
# (rl-baselines3-zoo hyperparams/dqn.yml; their published -100.8 +- 9.9 at 120k steps is one run) in
# dqnrepro's terms, plus Double DQN and 3-step returns. Every count is in env steps. No search of its
# own; on seeds 200-204 (five seeds in one process, 10 greedy eval episodes) RL Zoo's settings with
# Double DQN solved 3/5 (evals -100.7, -103.7, -98.8, -128.2, -120.3; IQM -108.2, below RL Zoo's one
# run, -100.8), and with 3-step returns (this preset) 4/5 (-100.1, -177.8, -100.8, -98.6, -98.6; IQM
# -99.8), ~13 min for the five on one core of this CPU while two other jobs ran. Those five seeds chose
# between the two, so `make zoo`'s ten (1000-1009) are the check.
#   python -m dqnrepro.train +experiment=mountaincar num_seeds=10
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: adam
  - override /env: mountaincar

experiment_name: mountaincar

budget:
  env_steps: 120_000
  episodes: null

network:
  hidden_sizes: [256, 256]    # RL Zoo: net_arch [256, 256]

replay:
  capacity: 10_000            # RL Zoo: buffer_size
  n_step: 3                   # reaching the flag (the episode's end) propagates 3 steps per update (RL Zoo: 1)

exploration:                  # RL Zoo: 1.0 -> 0.07 over exploration_fraction 0.2 of 120k steps
  start: 1.0
  end: 0.07
  decay_steps: 24_000
  warmup_steps: 0

target_update:
  period: 600                 # RL Zoo: target_update_interval (env steps)
  unit: env_steps

optimizer:
  lr: 4.0e-3                  # RL Zoo: learning_rate
  eps: 1.0e-5                 # Stable-Baselines3's Adam eps

agent:
  gamma: 0.98
  batch_size: 128
  learning_starts: 1_000
  train_every: 16             # RL Zoo: train_freq 16, gradient_steps 8
  gradient_steps: 8
  double_dqn: true            # van Hasselt et al. 2016 (SB3's DQN has none)
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0        # SB3: max_grad_norm
