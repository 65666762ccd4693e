# @package _global_
# "Reviving DeepMind's DQN: A Replication Study" (Briceno, Cerutti, Delisle, Genin; Østfold University
# College), exactly as its code ran: DQN on CartPole-v1, 10 rounds (seeds) x 1000 episodes.
#   python -m dqnrepro.train +experiment=cartpole_paper
# Comments mark where it differs from DQN (Mnih et al. 2015). Known flaws kept on purpose: truncation at
# 500 steps treated as terminal, a 1000-transition replay, epsilon ~0.1 from step 50 on.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 27.7 min (between 69 s and 54.2 min) (python -m dqnrepro.train +experiment=cartpole_paper).
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: exponential
  - override /target_update: soft_and_hard
  - override /reward_clip: clip
  - override /loss: huber
  - override /optimizer: adamw
  - override /env: cartpole

experiment_name: cartpole_paper
num_seeds: 10                 # the paper's 10 rounds

budget:
  env_steps: null
  episodes: 1_000             # per round

network:
  hidden_sizes: [128, 128]    # obs(4) -> 128 -> ReLU -> 128 -> ReLU -> 2 (Nature: a CNN)
  activation: relu

replay:
  capacity: 1_000             # MEMORY_SIZE (Nature: 1M)

exploration:                  # eps = 0.1 + 0.8 * exp(-steps / 10): ~0.1 after 50 steps (Nature: linear 1 -> 0.1 over 1M frames)
  start: 0.9
  end: 0.1
  decay_steps: 10             # env steps

target_update:                # soft tau 0.005 every env step + hard copy when episode % 1000 == 0 (Nature: hard every 10k updates)
  tau: 0.005
  every_env_steps: 1
  period: 1_000
  unit: episodes

reward_clip:                  # named by the paper; changes nothing on CartPole's +1 rewards
  low: -1.0
  high: 1.0

optimizer:                    # AdamW with amsgrad, PyTorch's defaults otherwise (Nature: RMSProp 2.5e-4)
  lr: 1.0e-4
  weight_decay: 0.01
  amsgrad: true

agent:
  gamma: 0.95                 # GAMMA (Nature: 0.99)
  batch_size: 128             # BATCH_SIZE (Nature: 32)
  learning_starts: 128        # no learning until the memory holds one batch (Nature: 50k frames)
  train_every: 1              # one update per env step (Nature: every 4)
  gradient_steps: 1
  double_dqn: false
  bootstrap_on_truncation: false  # THE PAPER'S FLAW: the 500-step time limit is treated as terminal
  grad_clip_value: 5.0        # clip_grad_value_(5)
  grad_clip_norm: null

eval:
  episodes: 10
  epsilon: 0.0
