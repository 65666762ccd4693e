# @package _global_
# The search behind mountaincar: MountainCar-v0, five seeds per trial (seeds 500-504, one process),
# the preset's 120k env steps, objective the mean of the five final greedy evaluations, around RL Zoo's
# tuned values (the preset's start): n-step returns, lr, gamma, exploration, target period, replay
# capacity, dueling, width. Eight trials fit a session on 2 cores (~7.5 min each, two at a time); with
# TPE's first ten trials random, that is a random search of eight.
#   python -m dqnrepro.train -m +experiment=mountaincar +hparams_search=mountaincar_multiseed
# The winner is then checked on ten seeds no trial used (`make zoo`'s 1000-1009; mountaincar.yaml says
# what it got).
defaults:
  - override /hydra/sweeper: optuna_search

seed: 500
num_seeds: 5
objective: mean
logging:
  mlflow: false                # the trials are many; the check on unseen seeds is what is logged
  progress: false
checkpoint:
  every_env_steps: null

hydra:
  sweeper:
    direction: maximize
    study_name: mountaincar_multiseed
    storage: sqlite:///optuna.db
    n_trials: 8
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      replay.n_step: choice(1, 3, 5)
      replay.capacity: choice(10000, 50000)
      optimizer.lr: tag(log, interval(1e-3, 8e-3))
      agent.gamma: choice(0.98, 0.99)
      exploration.decay_steps: choice(12000, 24000, 48000)   # env steps
      exploration.end: choice(0.02, 0.07)
      target_update.period: choice(300, 600, 1200)             # env steps
      network.dueling: choice(false, true)
      network.hidden_sizes: choice([128,128], [256,256])
