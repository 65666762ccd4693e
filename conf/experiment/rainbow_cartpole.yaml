# @package _global_
# Rainbow (Hessel et al. 2018) on CartPole-v1: all six ingredients (Double DQN, dueling, prioritized
# replay, 3-step returns, C51 with 51 atoms, noisy networks with epsilon 0) on the `cartpole` preset's
# network, optimiser and budget.
#   python -m dqnrepro.train +experiment=rainbow_cartpole num_seeds=10
defaults:
  - override /network: mlp
  - override /replay: prioritized
  - override /exploration: none
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber          # unused: C51's loss is its own cross-entropy
  - override /optimizer: adamw
  - override /learner: c51
  - override /env: cartpole

experiment_name: rainbow_cartpole

budget:
  env_steps: 50_000
  episodes: null

learner:
  num_atoms: 51
  v_min: 0.0          # CartPole's rewards are +1: returns lie in [0, 1 / (1 - gamma)] = [0, 100]
  v_max: 100.0

network:
  hidden_sizes: [128, 128]
  dueling: true
  noisy: true
  sigma0: 0.5         # Fortunato et al. 2018; Rainbow Table 1

replay:
  capacity: 50_000
  n_step: 3           # Rainbow Table 1
  alpha: 0.5          # Rainbow Table 1
  beta_start: 0.4
  beta_steps: ${budget.env_steps}

target_update:
  tau: 0.005
  every_env_steps: 1

optimizer:
  lr: 5.0e-4
  amsgrad: true

agent:
  gamma: 0.99
  batch_size: 128
  learning_starts: 1_000
  train_every: 1
  gradient_steps: 1
  double_dqn: true
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
