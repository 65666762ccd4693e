# @package _global_
# The multi-seed search behind `rainbow_cartpole`: all six of Rainbow's ingredients kept (Double DQN,
# dueling, prioritized replay, n-step returns, C51's 51 atoms on [0, 100], noisy nets with epsilon 0),
# over envs per agent and updates per iteration, noisy nets' sigma0, width, lr and its linear decay, the
# soft target rate, n, batch, warm-up, gamma and how often to evaluate, every trial stopped at its first
# periodic greedy eval of 500 (as `cartpole`). Six seeds per trial, 900-905, in one process (K = 6): none
# of the seeds the preset was tuned on before (100-169) nor of its check (the zoo's 1000-1009); the
# objective `unsolved_then_core_s`, minimised: seeds whose final greedy eval (10 episodes) stays below
# 475 first, then core-seconds per solved seed, its evaluations included.
#   python -m dqnrepro.train -m +experiment=rainbow_cartpole +hparams_search=rainbow_cartpole_solve_cost
# The study lives in benchmarks/results/rainbow_cartpole_solve_cost.db (committed): the same command from
# the project's root resumes it and adds n_trials trials. Its trials, their costs and the check on the
# zoo's seeds: benchmarks/results/rainbow_cartpole_search.md.
defaults:
  - override /hydra/sweeper: optuna_search

seed: 900
num_seeds: 6
objective: unsolved_then_core_s
budget:
  env_steps: 50_000
  stop_when_solved: true
  stop_score: 500
eval:
  episodes: 10
logging:
  mlflow: false                # trials are many; the check on the zoo's seeds is what is logged
  progress: false
checkpoint:
  every_env_steps: null

hydra:
  sweeper:
    direction: minimize
    study_name: rainbow_cartpole_solve_cost
    storage: sqlite:///benchmarks/results/rainbow_cartpole_solve_cost.db
    n_trials: 16
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      env.num_envs: choice(1, 4, 8)
      agent.gradient_steps: choice(1, 2)        # per iteration, i.e. per num_envs env steps
      network.sigma0: tag(log, interval(0.005, 0.5))
      network.hidden_sizes: choice([64,64], [128,128])
      optimizer.lr: tag(log, interval(3e-4, 1e-2))
      lr_schedule.end_factor: choice(1.0, 0.1, 0.01)   # 1.0: constant
      target_update.tau: tag(log, interval(0.005, 0.5))   # per iteration
      replay.n_step: choice(3, 5)
      agent.batch_size: choice(32, 64, 128)
      agent.learning_starts: choice(250, 500, 1000)     # env steps
      agent.gamma: choice(0.98, 0.99)
      eval.every_env_steps: choice(2500, 5000)
