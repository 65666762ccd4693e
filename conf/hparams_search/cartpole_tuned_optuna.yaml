# @package _global_
# The search that chose cartpole_tuned's settings: CartPole-v1 in 20k env steps, ten seeds per trial
# (one process, K = 10), objective the IQM of the ten final greedy evaluations.
#   python -m dqnrepro.train -m +experiment=cartpole_tuned +hparams_search=cartpole_tuned_optuna
# Check a winner on other seeds (seed=10) before trusting it: a search overfits its seeds.
defaults:
  - override /hydra/sweeper: optuna_search

num_seeds: 10
budget:
  env_steps: 20_000

hydra:
  sweeper:
    direction: maximize
    study_name: cartpole_tuned_optuna
    storage: sqlite:///optuna.db
    n_trials: 40
    n_jobs: 1
    sampler: tpe
    seed: 0
    params:
      optimizer.lr: tag(log, interval(3e-4, 3e-3))
      agent.batch_size: choice(32, 64, 128)
      agent.gamma: choice(0.98, 0.99)
      agent.train_every: choice(1, 2)                      # env steps per update
      agent.learning_starts: choice(500, 1000, 2000)       # env steps
      network.hidden_sizes: choice([64,64], [128,128], [256,256])
      target_update.tau: choice(0.005, 0.01, 0.02, 0.05)
      exploration.decay_steps: choice(2000, 5000, 10000)   # env steps
      exploration.end: choice(0.01, 0.05)
