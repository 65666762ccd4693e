# @package _global_
# Rainbow on MinAtar (Obando-Ceron & Castro 2021, "Revisiting Rainbow: Promoting more Insightful and
# Inclusive Deep Reinforcement Learning Research"; values from their gin files, e.g.
# Configs/rainbow_breakout.gin, and the Dopamine defaults those files leave in place), on Breakout by
# default (env=minatar_space_invaders | minatar_asterix | minatar_freeway | minatar_seaquest).
#   python -m dqnrepro.train +experiment=rainbow_minatar num_seeds=5
#   python -m dqnrepro.train -m +experiment=ablation_rainbow_minatar   # minus each ingredient
# Where this differs from their runs, and why:
# - Their gin's Rainbow is Dopamine's (C51 + 3-step + PER) with noisy nets, dueling and Double off;
#   the paper then adds each. Here all six of Hessel et al.'s ingredients are on, so that the ablation
#   removes one at a time; `network.noisy=false network.dueling=false agent.double_dqn=false
#   exploration=linear` with the schedule of rainbow_ablation/no_noisy_minatar.yaml give theirs.
# - Their network is MinAtar's conv 16 3x3 straight into the output layer; here MinAtar's own network
#   with its fc 128 layer (minatar_cnn), as every MinAtar preset of this project uses.
# - Their PER is Dopamine's (priorities sqrt(loss), beta fixed at 0.5); here Hessel et al.'s alpha 0.5,
#   beta 0.4 -> 1 (replay=prioritized_rainbow).
# MinAtar has no frame skip: a frame is an agent step is an env step of this loop.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 8.5 h (between 8.4 h and 8.6 h) (python -m dqnrepro.train +experiment=rainbow_minatar).
defaults:
  - override /network: minatar_cnn
  - override /replay: prioritized_rainbow   # alpha 0.5, beta 0.4 -> 1, n = 3 (update_horizon = 3)
  - override /exploration: none             # noisy nets explore
  - override /target_update: hard
  - override /reward_clip: none
  - override /loss: huber                   # unused: C51's loss is its own cross-entropy
  - override /optimizer: adam
  - override /learner: c51_minatar          # num_atoms 51, vmax 100 (v_min = -v_max)
  - override /env: minatar_breakout

experiment_name: rainbow_minatar

budget:
  env_steps: 10_000_000       # Runner.num_iterations 10 x training_steps 1M
  episodes: null

network:
  dueling: true
  noisy: true
  sigma0: 0.5                 # Fortunato et al. 2018

replay:
  capacity: 100_000           # replay_capacity

target_update:
  period: 1_000               # target_update_period, in frames
  unit: env_steps

optimizer:
  lr: 1.0e-4                  # create_optimizer.learning_rate
  eps: 3.125e-4               # create_optimizer.eps (0.01 / 32)

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 1_000      # min_replay_history
  train_every: 4              # update_period
  gradient_steps: 1
  double_dqn: true
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: null

eval:
  episodes: 30
  epsilon: 0.001              # Dopamine's epsilon_eval (on the mean weights of the noisy network)

checkpoint:
  every_env_steps: 100_000

logging:
  train_every_env_steps: 5_000
