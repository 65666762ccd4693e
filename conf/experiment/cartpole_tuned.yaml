# @package _global_
# CartPole-v1 solved fast and reliably. Starts from RL Baselines3 Zoo's DQN settings for CartPole-v1
# (rl_zoo3 hyperparams/dqn.yml: 50k steps, lr 2.3e-3, batch 64, buffer 100k, learning_starts 1000,
# target update every 10 steps, train every 256 steps with 128 gradient steps, eps 1 -> 0.04 over 8k
# steps, MLP 256x256), which solved 4 of 5 seeds when run here.
#   python -m dqnrepro.train +experiment=cartpole_tuned num_seeds=10
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: adam
  - override /env: cartpole

experiment_name: cartpole_tuned

budget:
  env_steps: 50_000
  episodes: null

network:
  hidden_sizes: [256, 256]

replay:
  capacity: 100_000

exploration:
  start: 1.0
  end: 0.04
  decay_steps: 8_000          # env steps
  warmup_steps: 0

target_update:
  period: 10
  unit: env_steps

optimizer:
  lr: 2.3e-3

agent:
  gamma: 0.99
  batch_size: 64
  learning_starts: 1_000      # env steps
  train_every: 256            # env steps
  gradient_steps: 128
  double_dqn: false
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
