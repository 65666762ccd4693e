# @package _global_
# Optuna search (TPE, seeded) over the cartpole_corrected preset's main settings. Each trial is one job; its
# objective is the IQM over its seeds of the final greedy evaluation (what the job returns).
#   python -m dqnrepro.train -m +experiment=cartpole_corrected +hparams_search=cartpole_optuna num_seeds=3
# The study lives in optuna.db in the folder the command runs from: the same command again resumes it
# and adds n_trials trials.
defaults:
  - override /hydra/sweeper: optuna_search

hydra:
  sweeper:
    direction: maximize
    study_name: cartpole_optuna
    storage: sqlite:///optuna.db
    n_trials: 20
    n_jobs: 1                  # trials in sequence; a trial's seeds already share one process
    sampler: tpe
    seed: 0
    params:
      optimizer.lr: tag(log, interval(1e-4, 3e-3))
      agent.batch_size: choice(32, 64, 128)
      target_update.every_env_steps: choice(1, 4, 10)      # the soft target update's period, env steps
      replay.capacity: choice(10000, 50000, 100000)        # transitions per agent
      exploration.decay_steps: choice(5000, 10000, 20000)  # env steps
      network.hidden_sizes: choice([64,64], [128,128], [256,256])
