# @package _global_
# Rainbow (Hessel et al. 2018) on CartPole-v1: all six ingredients (Double DQN, dueling, prioritized
# replay, 3-step returns, C51 with 51 atoms, noisy networks with sigma0 0.01 and epsilon 0) on the
# `cartpole` preset's solver: 8 envs per agent, 128x128, AdamW 9.1e-3, a soft target of 0.254 per
# iteration, an update of 64 per iteration after 250 env steps, a greedy eval of 10 episodes every 5k
# env steps and a stop at the first whose every episode reaches 500; at most 50k env steps.
#   python -m dqnrepro.train +experiment=rainbow_cartpole num_seeds=10
#   python -m dqnrepro.train -m +experiment=ablation_rainbow_cartpole   # minus each ingredient
# Found by an Optuna search (conf/hparams_search/rainbow_cartpole_solve_cost.yaml: six-seed trials on
# seeds 900-905, stopped when solved, objective seeds unsolved then core-seconds per solved seed;
# benchmarks/results/rainbow_cartpole_search.md has every trial): 16 trials in two pieces, ~21 min of
# both cores (AMD EPYC), 10 of them queued by hand. The earlier preset (below) stopped at 500 solved
# 5/6 at ~78 core-s per solved seed; the cartpole solver with Rainbow's ingredients 5/6 at 16; with a
# batch of 64 (trial 10, these settings) 6/6 at 10; with sigma0 0.05 or its lr decaying to 10%, 6/6
# too (11 and 12), and TPE's trial 14 (sigma0 0.106, lr 6.4e-3, tau 0.113, batch 128) 6/6 at 19.
# Checked once on the zoo's seeds 1000-1009, never used in either search (`make zoo`, docs/zoo.md; AMD
# EPYC, 2 cores, 2026-12-23): 8/10 solved (95% Wilson interval 49-94%), one seed short of the goal of
# 9/10: seed 1001 stopped at a periodic eval of 500 at 35k env steps and its final eval on fresh
# episodes said 413.3; seed 1005 never reached 500 and ended at 466.9. 83 s for the ten (two jobs of five).
# Before 2026-12-23 the preset was a 64x64 network, lr 1e-3 decaying linearly to 10%, a soft target of
# 0.01 every env step, batch 128 after 1,000 env steps, one env per agent, no stop; its history:
# Not quite the goal (greedy eval >= 475 on 9 of 10 unseen seeds): 9/10 of the unseen seeds 120-129
# (329.7 short) but 7/10 of seeds 140-149 (352.5, 186.9 and 469.7 short) and 7/10 of seeds 160-169,
# never used before the final check (410.3, 396.7 and 109.9 short): 23 of 30 unseen seeds, 77%.
# Chosen on seeds 100-109 (50k env steps, 10 greedy eval episodes each), one change at a time: the
# cartpole preset's 128x128 and lr 5e-4 solved 1/10; 64x64, 4/10; lr 1e-3 decaying linearly to 1%,
# 4/10; then noisy sigma0 0.1, 6/10; 0.05, 7/10 (6/10 of unseen seeds 110-119); sigma0 0.1 with lr
# 5e-4, 5/10; hard target updates every 500 steps, 2/10; sigma0 0.02, 8/10; sigma0 0.05 with tau 0.01,
# 8/10; sigma0 0.02 with tau 0.01, 8/10; sigma0 0.01 with tau 0.01, 9/10 (mean 495.8; 8/10 of seeds
# 120-129, 6/10 of seeds 140-149); the same with random actions for the first 1,000 steps, 7/10; two
# updates per env step (agent.gradient_steps=2), 8/10 (and 7/10 of seeds 130-139: not kept); the lr
# decaying to 10% instead of 1% (the earlier preset), 9/10 (mean 496.2), kept because it did at least as
# well on every seed set (unseen 120-149: 16/20 against 14/20). Then, on seeds 140-149 (7/10 with the
# earlier settings): sigma0 0.005, 6/10; batch 256, 7/10; neither kept. The papers' sigma0 0.5 is far too much
# noise here: 0.01 leaves exploration mostly to the learned noise scales. Ten seeds take ~10-18 min on
# one core of this CPU.
# What solved every seed tried: minus noisy nets (epsilon-greedy 1.0 -> 0.05 over 10k steps instead,
# `+rainbow_ablation=no_noisy`): with the earlier settings (sigma0 0.05, tau 0.005) 10/10 of the unseen
# seeds 110-119, and with the earlier preset's 5/5 of seeds 0-4 in the ablation, where the preset solved 4/5
# (docs/ablation_rainbow_cartpole.md); left as an option, since Rainbow has noisy nets.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-23): about 32 s (between 10 s and 65 s) (python -m dqnrepro.train +experiment=rainbow_cartpole).
defaults:
  - override /network: mlp
  - override /replay: prioritized_rainbow   # alpha 0.5, beta 0.4 -> 1, 3-step returns (Table 1)
  - override /exploration: none
  - override /target_update: soft
  - override /reward_clip: none
  - override /loss: huber          # unused: C51's loss is its own cross-entropy
  - override /optimizer: adamw
  - override /lr_schedule: linear
  - override /learner: c51_cartpole          # 51 atoms on [0, 100]
  - override /env: cartpole

experiment_name: rainbow_cartpole

env:
  num_envs: 8                 # envs per agent: one forward over eight observations per iteration

budget:
  env_steps: 50_000           # per agent, at most
  episodes: null
  stop_when_solved: true
  stop_score: 500             # every periodic eval episode at the time limit, as `cartpole`

eval:
  episodes: 10
  every_env_steps: 5_000

network:
  hidden_sizes: [128, 128]
  dueling: true
  noisy: true
  sigma0: 0.01        # the papers' 0.5 (Fortunato et al. 2018; Rainbow Table 1) solved 4/10 seeds here

replay:
  capacity: 50_000

target_update:               # Polyak, every iteration (eight env steps), as `cartpole`
  tau: 0.254
  every_env_steps: 1

optimizer:
  lr: 9.1e-3                  # `cartpole`'s 9.1035e-3 as the search queued it
  amsgrad: true

lr_schedule:                  # constant: the search's trial ran the linear schedule at end factor 1
  end_factor: 1.0             # (decaying to 10%: 6/6 too, at 12 core-s per solved seed against 10)
  total_iters: ${budget.env_steps}

agent:
  gamma: 0.99
  batch_size: 64
  learning_starts: 250        # env steps
  train_every: 1
  gradient_steps: 1
  double_dqn: true
  bootstrap_on_truncation: true
  grad_clip_norm: 10.0
