# @package _global_
# LunarLander-v3 (land between the flags; solved: greedy eval >= 200, Gymnasium's reward_threshold),
# 100k env steps as RL Zoo's DQN row (rl-baselines3-zoo hyperparams/dqn.yml, tuned for v2; their
# published 154.4 +- 79.2 at 100k steps is one run of v2), in dqnrepro's terms, plus Double DQN. 100k
# steps is short of solving: `lunarlander` (searched, 200k) aims at 200. Needs the `box2d` extra (make install).
# Named `lunarlander` until 2026-12-23; the runs quoted below were logged under that name.
# No search of its own: checked as it is on seeds 200-204 (five seeds in one process, 10 greedy eval
# episodes): evals 131.3, 191.7, 197.4, 178.6, 101.3, IQM 167.2 (RL Zoo's one run of v2: 154.4), none
# at 200; ~21 min for the five on one core of this CPU while two other jobs ran. `make zoo`'s check
# on ten unseen seeds 1000-1009 (docs/zoo.md): IQM 191.6, mean 187.3, 4/10 at 200 (evals 244.3, 77.4,
# 173.4, 278.9, 156.5, 154.8, 197.6, 223.8, 243.7, 123.1): at or above RL Zoo's 154.4, as the goal asks.
#   python -m dqnrepro.train +experiment=lunarlander_rlzoo num_seeds=10
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-23): about 5.3 min (python -m dqnrepro.train +experiment=lunarlander_rlzoo).
defaults:
  - override /network: mlp
  - override /replay: uniform
  - override /exploration: linear
  - override /target_update: hard
  - override /reward_clip: none
  - override /loss: huber
  - override /optimizer: adam
  - override /env: lunarlander

experiment_name: lunarlander_rlzoo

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
