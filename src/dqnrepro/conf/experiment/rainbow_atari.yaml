# @package _global_
# Rainbow (Hessel, Modayil, van Hasselt et al. 2018, "Rainbow: Combining Improvements in Deep RL"),
# Table 1, on an Atari game (Pong by default; env.id=ALE/<Game>-v5 for others). Every count is in
# agent steps (4 emulator frames each), as nature_dqn.yaml explains; the paper's table gives frames.
#   python -m dqnrepro.train +experiment=rainbow_atari device=cuda
# Dopamine's full_rainbow.gin reads the paper differently in two places: its priorities are
# sqrt(loss) with no alpha exponent beyond that and a fixed importance exponent; here the paper's
# alpha 0.5 and beta 0.4 -> 1 over training.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 409.7 h (python -m dqnrepro.train +experiment=rainbow_atari).
defaults:
  - override /network: nature_cnn
  - override /replay: prioritized
  - override /exploration: none       # noisy nets explore (Table 1: "Noisy Nets sigma0 0.5", epsilon 0)
  - override /target_update: hard
  - override /reward_clip: sign
  - override /loss: huber             # unused: C51's loss is its own cross-entropy
  - override /optimizer: adam
  - override /learner: c51
  - override /env: atari_pong

experiment_name: rainbow_atari

budget:
  env_steps: 50_000_000       # agent steps (200M frames)
  episodes: null

learner:
  num_atoms: 51               # Table 1: "Distributional atoms 51"
  v_min: -10.0                # Table 1: "Distributional min/max values [-10, 10]"
  v_max: 10.0

network:
  dueling: true
  noisy: true
  sigma0: 0.5                 # Table 1: "Noisy Nets sigma0 0.5"

replay:
  capacity: 1_000_000         # transitions
  n_step: 3                   # Table 1: "Multi-step returns n 3"
  alpha: 0.5                  # Table 1: "Prioritization exponent omega 0.5"
  beta_start: 0.4             # Table 1: "Prioritization importance sampling beta 0.4 -> 1.0"
  beta_steps: ${budget.env_steps}

target_update:
  period: 8_000               # Table 1: "Target network period 32K frames" = 8k agent steps
  unit: env_steps

optimizer:
  lr: 6.25e-5                 # Table 1: "Adam learning rate 0.0000625"
  eps: 1.5e-4                 # Table 1: "Adam epsilon 1.5 x 10^-4"

agent:
  gamma: 0.99
  batch_size: 32
  learning_starts: 20_000     # Table 1: "Min history to start learning 80K frames" = 20k agent steps
  train_every: 4
  gradient_steps: 1
  double_dqn: true
  bootstrap_on_truncation: true
  grad_clip_value: null
  grad_clip_norm: 10.0        # Dopamine's and the paper's code: gradients clipped to norm 10

eval:
  episodes: 30
  epsilon: 0.0

checkpoint:
  every_env_steps: 500_000

logging:
  train_every_env_steps: 10_000
