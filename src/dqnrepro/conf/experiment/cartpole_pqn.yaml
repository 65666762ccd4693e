# @package _global_
# PQN on CartPole-v1 (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning", arXiv
# 2407.04811): no replay memory and no target network. Each agent acts in 16 envs; every 16 steps of
# each (a rollout of 256 transitions) its Q(lambda) returns (lambda 0.54) are computed backwards with
# the network as it is, then regressed on (MSE) in 2 epochs of 8 minibatches of 32; RAdam, lr 4.25e-3
# annealed linearly to 0 over the 200k-step budget; LayerNorm after both hidden layers of a 64x64 MLP;
# epsilon 1 -> 0.1 over the first 25k env steps; a greedy evaluation of 10 episodes every 20k env steps,
# and the agent stops at the first one whose every episode reaches the 500-step limit.
#   python -m dqnrepro.train +experiment=cartpole_pqn
#   python -m dqnrepro.train +experiment=cartpole_pqn num_seeds=10     # ten seeds as one population
# Sources of the values: the algorithm and its shape (rollouts of many envs, Q(lambda), epochs of
# minibatches, LayerNorm, RAdam, lr annealed to 0, gradient norm 10, MSE) are the paper's and purejaxql's
# (purejaxql/config/alg/pqn_cartpole.yaml: 32 envs x 64 steps, 4 epochs x 16 minibatches, lr 1e-4, lambda
# 0.95, 256x256, 500k steps, a GPU's settings). The numbers are an Optuna search's
# (conf/hparams_search/cartpole_pqn_solve_cost.yaml: TPE, 40 trials of six seeds, 800-805, as one
# population each, stopped at a periodic eval of 500, 200k env steps at most; objective: seeds unsolved,
# then core-seconds per solved seed; 11.4 min of both cores, started from a draft of 16 envs x 32 steps,
# 4 x 4, lr 1e-3, lambda 0.65, 128x128, which solved 5/6): 31 of 40 trials solved 6/6. The four best
# were trained on 20 validation seeds, 820-839, one process of 20 each: three solved 20/20 (trials 25,
# 30, 32), trial 37 19/20; this is trial 25, 20/20 at 1.8 core-seconds per solved seed (its process's CPU
# time over 20, start-up included), the cheapest of the three (benchmarks/results/cartpole_pqn_search.md).
# Checked once on 20 seeds no stage used, 2000-2019 (benchmarks/time_to_solve.py, rows cartpole_pqn and
# cartpole_pqn_k10): docs/pqn.md.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 24 s (between 8 s and 41 s) (python -m dqnrepro.train +experiment=cartpole_pqn).
defaults:
  - override /network: mlp
  - override /replay: rollout
  - override /exploration: linear
  - override /target_update: hard   # unused: PQN reads no target network
  - override /reward_clip: none
  - override /loss: mse
  - override /optimizer: radam
  - override /lr_schedule: linear_budget
  - override /learner: pqn
  - override /env: cartpole

experiment_name: cartpole_pqn

env:
  num_envs: 16                # envs per agent

budget:
  env_steps: 200_000          # per agent, at most (also the lr schedule's length)
  episodes: null
  stop_when_solved: true
  stop_score: 500             # every periodic eval episode at the time limit

eval:
  episodes: 10
  every_env_steps: 20_000

network:
  hidden_sizes: [64, 64]
  layer_norm: true

replay:                       # the rollout: 16 steps of each of the 16 envs
  num_steps: 16
  update_epochs: 2
  num_minibatches: 8          # of 32 transitions

learner:
  q_lambda: 0.5423050179190139   # the trial's values, unrounded: the validation ran these exact settings

exploration:
  start: 1.0
  end: 0.1
  decay_steps: 25_000         # env steps (every env of the agent counts)
  warmup_steps: 0

optimizer:
  lr: 0.004250096865026662    # annealed linearly to 0 over the budget (lr_schedule=linear_budget)

agent:
  gamma: 0.99
  grad_clip_norm: 10.0
