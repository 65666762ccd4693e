# @package _global_
# The search that chose cartpole_tuned's settings: CartPole-v1 in 15k-25k env steps, ten seeds per
# trial (one process, K = 10), objective the mean of the ten final greedy evaluations (the IQM would
# ignore the worst seeds, and the preset is meant to solve every seed).
#   python -m dqnrepro.train -m +experiment=cartpole_tuned +hparams_search=cartpole_tuned_optuna
# Check a winner on other seeds (seed=10) before trusting it: a search overfits its seeds.
defaults:
  - override /hydra/sweeper: optuna_search

num_seeds: 10
objective: mean

hydra:
  sweeper:
    direction: maximize
    study_name: cartpole_tuned_optuna
    storage: sqlite:///optuna.db
    n_trials: 30
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      budget.env_steps: choice(15000, 20000, 25000)
      network.hidden_sizes: choice([64,64], [128,128])
      optimizer.lr: tag(log, interval(3e-4, 3e-3))
      agent.batch_size: choice(64, 128)
      agent.gamma: choice(0.98, 0.99)
      agent.learning_starts: choice(500, 1000)         # env steps
      target_update.tau: choice(0.005, 0.01, 0.02)
      exploration.decay_steps: choice(2000, 5000, 10000)   # env steps
      exploration.end: choice(0.01, 0.05)
      lr_schedule.end_factor: choice(1.0, 0.1, 0.01)   # 1.0: constant lr
