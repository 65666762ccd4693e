# @package _global_
# CartPole-v1 that solves (nearly) every seed: C51 with 3-step returns, Double DQN and a dueling
# 128x128 network, found by an Optuna search over the whole toolbox on a multi-seed objective
# (conf/hparams_search/cartpole_tuned_multiseed.yaml: 16 TPE trials of five seeds 300-304, 30k env
# steps each, objective the mean of the five final greedy evals; this is trial 11, one of the two at
# 500.0, the lr rounded to 1.11e-3), trained here for 50k env steps.
#   python -m dqnrepro.train +experiment=cartpole_tuned num_seeds=10
# Checked on 20 seeds no trial used, 400-419 (two processes of ten, 50k env steps, 10 greedy eval
# episodes each): 20/20 solved, every final eval 500.0 (95% Wilson interval for the solve rate:
# 84-100%). The preset it replaces (DQN, 64x64, 25k env steps) solved 5/10 of seeds 0-9 and 5/10 of
# seeds 10-19. A C51 update on 128x128 costs more than that DQN's on 64x64: ten seeds (400-409, one
# process, K = 10, MLflow on) took 9 min 18 s on one core of this CPU while another job ran on the other.
# `make zoo`'s ten seeds 1000-1009 (two processes of five, both cores): 10/10 at 500.0 in 288 s; retrained
# for the ledger (docs/zoo.md): 10/10 at 500.0, 415 s for the ten (AMD EPYC, 2 cores).
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 2.4 min (python -m dqnrepro.train +experiment=cartpole_tuned).
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber          # unused: C51's loss is its own cross-entropy
  - override /optimizer: adamw
  - override /lr_schedule: linear
  - override /learner: c51_cartpole          # 51 atoms on [0, 100] (Bellemare et al. 2017)
  - override /env: cartpole

experiment_name: cartpole_tuned

budget:
  env_steps: 50_000
  episodes: null

network:
  hidden_sizes: [128, 128]
  dueling: true               # Wang et al. 2016

replay:
  capacity: 50_000            # transitions per agent: the whole budget, as in the search's trials
  n_step: 3                   # 3-step returns (the search's 5 and 1 did worse on average)

exploration:
  start: 1.0
  end: 0.05
  decay_steps: 10_000         # env steps
  warmup_steps: 0

target_update:
  tau: 0.02
  every_env_steps: 1

optimizer:
  lr: 1.11e-3
  amsgrad: true

lr_schedule:                  # lr decays linearly to 1% of its start over the budget
  end_factor: 0.01
  total_iters: ${budget.env_steps}

agent:
  gamma: 0.99
  batch_size: 64
  learning_starts: 500        # env steps
  train_every: 1              # env steps: one update per env step
  gradient_steps: 1
  double_dqn: true            # van Hasselt et al. 2016
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
