# @package _global_
# The search behind `cartpole_pqn`: PQN's rollout (envs per agent, steps per env, epochs, minibatches),
# lr (RAdam, annealed to 0 over the 200k budget), lambda, exploration, width, gamma and how often to
# evaluate, every trial stopped at its first periodic greedy eval of 500. Six seeds per trial, 800-805,
# in one process (K = 6); the objective `unsolved_then_core_s`, minimised: seeds whose final greedy
# eval (10 episodes) stays below 475 first, then core-seconds per solved seed, evaluations included.
# The first trial is the draft the search started from (16 envs, 32 steps, 4 x 4, lr 1e-3, lambda 0.65).
#   python -m dqnrepro.train -m +experiment=cartpole_pqn +hparams_search=cartpole_pqn_solve_cost
# Then the best trials on 20 validation seeds (820-839) and the best of those checked on 20 seeds no
# stage used, 2000-2019 (benchmarks/time_to_solve.py's): benchmarks/results/cartpole_pqn_search.md.
defaults:
  - override /hydra/sweeper: optuna_search

seed: 800
num_seeds: 6
objective: unsolved_then_core_s
budget:
  env_steps: 200_000
  stop_when_solved: true
  stop_score: 500
eval:
  episodes: 10
logging:
  mlflow: false                # trials are many and short; the check on unseen seeds is what is logged
  progress: false
checkpoint:
  every_env_steps: null

hydra:
  sweeper:
    direction: minimize
    study_name: cartpole_pqn_solve_cost
    storage: sqlite:///optuna.db
    n_trials: 40
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      env.num_envs: choice(8, 16, 32)
      replay.num_steps: choice(8, 16, 32, 64)
      replay.update_epochs: choice(1, 2, 4)
      replay.num_minibatches: choice(1, 2, 4, 8)
      optimizer.lr: tag(log, interval(1e-4, 5e-3))
      learner.q_lambda: interval(0.0, 0.95)
      exploration.decay_steps: choice(10000, 25000, 50000, 100000)   # env steps
      exploration.end: choice(0.01, 0.05, 0.1)
      network.hidden_sizes: choice([64,64], [128,128])
      agent.gamma: choice(0.98, 0.99)
      eval.every_env_steps: choice(5000, 10000, 20000)
