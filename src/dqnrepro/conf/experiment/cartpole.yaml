# @package _global_
# CartPole-v1, every seed solved, fast: the project's CartPole preset by core-seconds per solved seed.
# C51 (51 atoms on [0, 100]) with 3-step returns on a 128x128 MLP, eight envs per agent and one update
# of a 32-transition batch per iteration (one per eight env steps), a high lr (9.1e-3) and a fast soft
# target (0.254 per iteration), exploration over the first 2,500 env steps; a greedy evaluation of 10
# episodes every 5,000 env steps, and the agent stops at the first one whose every episode reaches
# the 500-step limit (budget.stop_score), then its final evaluation on 10 fresh episodes says solved.
#   python -m dqnrepro.train +experiment=cartpole            # `make train`
#   python -m dqnrepro.train +experiment=cartpole num_seeds=20  # 20 seeds as one population
# Found by an Optuna search (conf/hparams_search/cartpole_solve_cost.yaml: TPE, 50 trials of six seeds,
# 600-605, stopped when solved at the threshold 475, at most 25k env steps; objective: seeds unsolved,
# then core-seconds per solved seed; 24.6 min of both cores): 15 trials solved 6/6, the best at 3-4
# agent core-seconds per seed. The four best were then trained on 20 validation seeds, 610-629 (one
# process each, 50k env steps at most), stopping at 475 and at 500: stopping at 475 left 1-2 seeds
# whose final eval fell just under it (445-497) in every one; at 500 this setting (trial 40) solved
# 20/20 at 3.7 core-seconds per solved seed (its process's CPU time over 20, start-up included), the
# best of the eight (benchmarks/results/cartpole_search.md has every number).
# Checked once on 20 seeds neither the search nor the validation used, 2000-2019 (benchmarks/
# time_to_solve.py, `make bench`; AMD EPYC, 2 cores, AVX2, one torch thread; commit 8c9f34a): 19/20
# solved (95% Wilson interval 76-99%), every final eval 500.0 but seed 2009's 472.0 (it stopped at a
# periodic eval of 500 and then dropped 28 steps on fresh episodes). One process per seed: 14.2
# core-seconds per solved seed, start-up included (median wall 13.5 s); the 20 seeds as one population
# in one process: 4.4 (99 s wall), the same 19/20 with the same evals (a population trains each seed as
# alone). Stable-Baselines3's DQN with RL Zoo's settings in the same run: 13/20, 117.0 core-s per
# solved seed; cartpole_corrected (this preset until 2026-12-20): 7/10, 139.8.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 12 s (between 7 s and 28 s) (python -m dqnrepro.train +experiment=cartpole).
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber          # unused: C51's loss is its own cross-entropy
  - override /optimizer: adamw
  - override /learner: c51_cartpole          # 51 atoms on [0, 100] (Bellemare et al. 2017)
  - override /env: cartpole

experiment_name: cartpole

env:
  num_envs: 8                 # envs per agent: one forward over eight observations per iteration

budget:
  env_steps: 50_000           # per agent, at most (the validation's seeds stopped at 5k-35k)
  episodes: null
  stop_when_solved: true
  stop_score: 500             # every periodic eval episode at the time limit (475 stopped some too soon)

eval:
  episodes: 10
  every_env_steps: 5_000

network:
  hidden_sizes: [128, 128]
  dueling: false

replay:
  capacity: 50_000            # transitions per agent: the whole budget (a multiple of num_envs)
  n_step: 3

exploration:
  start: 1.0
  end: 0.05
  decay_steps: 2_500          # env steps (every env of the agent counts)
  warmup_steps: 0

target_update:                # Polyak, every iteration (eight env steps)
  tau: 0.25434828009158256
  every_env_steps: 1

optimizer:
  lr: 0.009103540282094171    # the trial's value, unrounded: the validation ran these exact settings
  amsgrad: true

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 250        # env steps
  train_every: 1              # env steps: a learning phase every iteration
  gradient_steps: 1           # updates per phase, i.e. per eight env steps
  double_dqn: false
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
