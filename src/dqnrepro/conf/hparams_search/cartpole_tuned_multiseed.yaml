# @package _global_
# The search behind cartpole_tuned (issue: solve every seed): CartPole-v1, five seeds per trial (seeds
# 300-304, one process), objective the mean of their final greedy evaluations, over the whole toolbox:
# n-step returns, Double DQN, dueling, prioritized replay, the C51 learner, network width, lr and its
# schedule, soft target rate, exploration. Trials train 30k env steps, fewer than the preset's 50k, so
# that fewer settings saturate the objective at 500 and the kept one has a margin at 50k.
#   python -m dqnrepro.train -m +experiment=cartpole_tuned +hparams_search=cartpole_tuned_multiseed
# The winner is then checked on 20 seeds no trial used (cartpole_tuned.yaml says which and how many).
# A trial's `replay=` choice loads that option whole, so its capacity is the option's 100k (the whole
# budget), not the preset's.
defaults:
  - override /hydra/sweeper: optuna_search

seed: 300
num_seeds: 5
objective: mean
budget:
  env_steps: 30_000
logging:
  mlflow: false                # trials are many and short; the check on unseen seeds is what is logged
  progress: false
checkpoint:
  every_env_steps: null

hydra:
  sweeper:
    direction: maximize
    study_name: cartpole_tuned_multiseed
    storage: sqlite:///optuna.db
    n_trials: 24
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      replay: choice(uniform, prioritized_rainbow)
      learner: choice(dqn, c51_cartpole)
      replay.n_step: choice(1, 3, 5)
      agent.double_dqn: choice(false, true)
      network.dueling: choice(false, true)
      network.hidden_sizes: choice([64,64], [128,128])
      optimizer.lr: tag(log, interval(3e-4, 3e-3))
      lr_schedule.end_factor: choice(1.0, 0.1, 0.01)   # 1.0: constant lr
      target_update.tau: choice(0.005, 0.01, 0.02)
      exploration.decay_steps: choice(2000, 5000, 10000)   # env steps
      exploration.end: choice(0.01, 0.05)
      agent.gamma: choice(0.98, 0.99)
      agent.batch_size: choice(64, 128)
