# @package _global_
# Acrobot-v1 (swing the tip above the bar; -1 per step, 500 steps at most; solved: greedy eval >= -100,
# Gymnasium's reward_threshold), 100k env steps: RL Zoo's tuned DQN settings for it (rl-baselines3-zoo
# hyperparams/dqn.yml; their published -76.6 +- 11.8 at 100k steps is one run) in dqnrepro's terms, plus
# Double DQN. Every count is in env steps. No search of its own: checked as it is on seeds 200-204
# (five seeds in one process, 100k env steps, 10 greedy eval episodes): 5/5 solved, evals -70.7,
# -69.7, -82.7, -78.1, -76.1, IQM -75.0 (RL Zoo's one run: -76.6), ~16 min for the five on one core
# of this CPU while two other jobs ran. `make zoo`'s check on ten unseen seeds 1000-1009, retrained for
# the ledger (docs/zoo.md): IQM -75.5 [-86.9, -71.0] (goal: at or above RL Zoo's -76.6: met, by 1.1),
# mean -80.1, 9/10 solved (one seed -121.7); 1174 s for the ten (two processes of five, AMD EPYC, 2 cores).
#   python -m dqnrepro.train +experiment=acrobot num_seeds=10
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 4.7 min (python -m dqnrepro.train +experiment=acrobot).
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: adam
  - override /env: acrobot

experiment_name: acrobot

budget:
  env_steps: 100_000
  episodes: null

network:
  hidden_sizes: [256, 256]    # RL Zoo: net_arch [256, 256]

replay:
  capacity: 50_000            # RL Zoo: buffer_size

exploration:                  # RL Zoo: 1.0 -> 0.1 over exploration_fraction 0.12 of 100k steps
  start: 1.0
  end: 0.1
  decay_steps: 12_000
  warmup_steps: 0

target_update:
  period: 250                 # RL Zoo: target_update_interval (env steps)
  unit: env_steps

optimizer:
  lr: 6.3e-4                  # RL Zoo: learning_rate
  eps: 1.0e-5                 # Stable-Baselines3's Adam eps

agent:
  gamma: 0.99
  batch_size: 128
  learning_starts: 1_000      # RL Zoo: 0 (SB3 then samples a batch of 128 from the first few steps)
  train_every: 4              # RL Zoo: train_freq 4 with gradient_steps -1 = 4 updates every 4 steps
  gradient_steps: 4
  double_dqn: true            # van Hasselt et al. 2016 (SB3's DQN has none)
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0        # SB3: max_grad_norm
