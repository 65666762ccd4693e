# @package _global_
# PQN on MinAtar (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning", arXiv
# 2407.04811), Breakout by default (env=minatar_space_invaders | minatar_asterix | minatar_freeway |
# minatar_seaquest env.num_envs=128 for the others: a game chosen on the command line starts from its
# env option's own one env per agent): no replay memory, no target network, Q(lambda) over each rollout.
#   python -m dqnrepro.train +experiment=minatar_pqn                       # purejaxql's 10M frames
#   python -m dqnrepro.train +experiment=minatar_pqn budget.env_steps=2_000_000 num_seeds=5
# Values: purejaxql's MinAtar config (purejaxql/config/alg/pqn_minatar.yaml, "adapted from Atari"):
# 128 envs, 32 steps per env per rollout, 2 epochs x 32 minibatches (of 128), RAdam lr 5e-4 annealed
# linearly to 0 over the budget, gradient norm 10, gamma 0.99, lambda 0.65, epsilon 1 -> 0.05 over the
# first 10% of the budget, 10M env steps; its network (purejaxql/pqn_minatar.py) is MinAtar's (conv 16
# 3x3, fc 128) with LayerNorm after the conv and the fc layer. Differences: its MinAtar is gymnax's
# port, this one the original with sticky actions (p 0.1, as minatar_dqn); its loss 0.5 x squared error,
# here the squared error (the same direction; RAdam is scale-free but for its eps); torch's LayerNorm eps
# 1e-5 (flax's 1e-6); its He-normal init, here the project's default init (PyTorch's).
# Against minatar_dqn at equal wall time: docs/pqn.md.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 28.0 min (between 25.8 min and 30.1 min) (python -m dqnrepro.train +experiment=minatar_pqn).
defaults:
  - override /network: minatar_cnn
  - override /replay: rollout
  - override /exploration: linear
  - override /target_update: hard   # unused: PQN reads no target network
  - override /reward_clip: none
  - override /loss: mse
  - override /optimizer: radam
  - override /lr_schedule: linear_budget
  - override /learner: pqn
  - override /env: minatar_breakout

experiment_name: minatar_pqn

env:
  num_envs: 128               # envs per agent

budget:
  env_steps: 10_000_000       # frames (MinAtar has no frame skip), every env of the agent counted
  episodes: null

network:
  layer_norm: true

replay:
  num_steps: 32               # steps of each env per rollout: 4,096 transitions
  update_epochs: 2
  num_minibatches: 32         # of 128 transitions

learner:
  q_lambda: 0.65

exploration:                  # 1.0 -> 0.05 over the first 10% of the budget
  start: 1.0
  end: 0.05
  decay_steps: 1_000_000
  warmup_steps: 0

optimizer:
  lr: 5.0e-4

agent:
  gamma: 0.99
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: 10.0

eval:
  episodes: 30
  epsilon: 0.0
  every_env_steps: 500_000    # 20 periodic greedy evaluations: the learning curves of docs/minatar.md
  envs: 30                    # each evaluation's 30 episodes played at once (one forward per step)

checkpoint:
  every_env_steps: 500_000

logging:
  train_every_env_steps: 50_000
