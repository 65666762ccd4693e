# @package _global_
# CartPole-v1 fast: the corrected setup (experiment/cartpole.yaml) with the settings an Optuna search
# found for a 25k-env-step budget (conf/hparams_search/cartpole_tuned_optuna.yaml: 30 trials of ten
# seeds, objective the mean final greedy eval; its best trial, lr rounded to 2.06e-3).
#   python -m dqnrepro.train +experiment=cartpole_tuned num_seeds=10
# It does not solve every seed. Measured here (two processes of five agents, ~45 s for ten seeds on
# 2 cores): 5/10 of seeds 0-9 end with a greedy eval >= 475 (seeds 3-7; the others 123-471), and 5/10
# of seeds 10-19, which the search never saw. Solved counts of this size are fragile: the previous
# settings of this preset solved 7/10 with foreach AdamW and 1/10 with fused AdamW, which differ only
# in rounding (docs/performance.md).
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
  env_steps: 25_000
  episodes: null

network:
  hidden_sizes: [64, 64]      # 4x fewer multiply-adds per layer than 128x128

replay:
  capacity: 25_000            # transitions per agent: the whole budget

exploration:
  start: 1.0
  end: 0.05
  decay_steps: 2_000          # env steps
  warmup_steps: 0

target_update:
  tau: 0.01
  every_env_steps: 1

optimizer:
  lr: 2.06e-3
  amsgrad: true

lr_schedule:                  # lr decays linearly to 1% of its start over the budget
  end_factor: 0.01
  total_iters: ${budget.env_steps}   # ~ the budget's updates (one per env step after learning_starts)

agent:
  gamma: 0.98
  batch_size: 128
  learning_starts: 500        # env steps
  train_every: 1              # env steps: one update per env step
  gradient_steps: 1
  double_dqn: true            # van Hasselt et al. 2016
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
