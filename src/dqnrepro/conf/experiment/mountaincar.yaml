# @package _global_
# MountainCar-v0 (drive an underpowered car up the right hill; -1 per step, 200 steps at most; solved:
# greedy eval >= -110, Gymnasium's reward_threshold), 120k env steps: RL Zoo's tuned DQN settings for it
# (rl-baselines3-zoo hyperparams/dqn.yml; their published -100.8 +- 9.9 at 120k steps is one run) in
# dqnrepro's terms, plus Double DQN and 3-step returns, then searched: the values marked "search" are
# trial 4 of an 8-trial Optuna search around RL Zoo's values (conf/hparams_search/mountaincar_multiseed
# .yaml: five seeds 500-504 per trial, 120k env steps, objective the mean final greedy eval; trial 4
# got -100.7, trial 5 -100.8, the other six -112.8 to -200), the lr rounded to 1.74e-3.
# Before the search, on seeds 200-204: RL Zoo's values with Double DQN solved 3/5 (IQM -108.2), with
# 3-step returns 4/5 (IQM -99.8); on `make zoo`'s unseen seeds 1000-1009 the latter (256x256, lr 4e-3,
# epsilon to 0.07, target every 600 steps) got IQM -106.6, 7/10 solved, below RL Zoo's -100.8.
# These settings on the same unseen seeds 1000-1009: IQM -100.3 (goal: at or above RL Zoo's -100.8:
# met, by 0.5), mean -101.4, 9/10 solved, 190 s for the ten on two cores (the 256x256 version: 449 s).
# Retrained once for the ledger (docs/zoo.md, AMD EPYC, 2 cores, 304 s): IQM -102.6 [-109.4, -99.3],
# short of RL Zoo's -100.8 by 1.8, mean -105.0, 9/10 solved (evals -105.1, -97.9, -106.8, -105.4,
# -133.3, -103.8, -98.5, -96.4, -100.2, -102.3): the goal is within the interval, not met on this run.
#   python -m dqnrepro.train +experiment=mountaincar num_seeds=10
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 2.4 min (python -m dqnrepro.train +experiment=mountaincar).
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
  hidden_sizes: [128, 128]    # search (RL Zoo: net_arch [256, 256])

replay:
  capacity: 10_000            # RL Zoo: buffer_size
  n_step: 3                   # reaching the flag (the episode's end) propagates 3 steps per update (RL Zoo: 1)

exploration:                  # RL Zoo: 1.0 -> 0.07 over exploration_fraction 0.2 of 120k steps
  start: 1.0
  end: 0.02                   # search (RL Zoo: 0.07)
  decay_steps: 24_000
  warmup_steps: 0

target_update:
  period: 300                 # search, env steps (RL Zoo: target_update_interval 600)
  unit: env_steps

optimizer:
  lr: 1.74e-3                 # search (RL Zoo: learning_rate 4e-3)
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
