# @package _global_
# The search behind `cartpole`: the DQN family with a replay (DQN or C51, Double, dueling, n-step),
# envs per agent and updates per iteration, network width, batch, lr, soft target rate, exploration,
# warm-up and how often to evaluate, every trial stopped when solved. Six seeds per trial, 600-605, in
# one process (K = 6); the objective `unsolved_then_core_s`, minimised: seeds whose final greedy eval
# (10 episodes) stays below 475 first, then core-seconds per solved seed, its evaluations included.
# Trials stop at 25k env steps, the preset at 50k (a constant lr and exploration counted in env steps:
# the first 25k are the same steps). Left out after two false starts: fewer than four envs per agent
# (with up to four updates per iteration, an update per env step or more: it costs ~4x as much as one
# per four, docs/performance.md) and 256-wide layers (a trial of them took over ten minutes where its
# batch-mate took 69 s). That batch-mate (C51, E = 8, four updates per iteration, 6/6 solved) was
# enqueued as the first trial, so the search starts from a setting known to solve.
#   python -m dqnrepro.train -m +experiment=cartpole_corrected +hparams_search=cartpole_solve_cost
# Then the four best trials on 20 validation seeds, 610-629, stopping at 475 and at 500 (budget.stop_score),
# and the best of those eight checked on 20 seeds neither stage used, 2000-2019 (benchmarks/time_to_solve.py's):
# benchmarks/results/cartpole_search.md and conf/experiment/cartpole.yaml have the counts.
defaults:
  - override /hydra/sweeper: optuna_search

seed: 600
num_seeds: 6
objective: unsolved_then_core_s
budget:
  env_steps: 25_000
  stop_when_solved: true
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
    study_name: cartpole_solve_cost
    storage: sqlite:///optuna.db
    n_trials: 50
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      learner: choice(dqn, c51_cartpole)
      env.num_envs: choice(4, 8)
      agent.gradient_steps: choice(1, 2, 4)     # per iteration, i.e. per num_envs env steps
      network.hidden_sizes: choice([64,64], [128,128])
      network.dueling: choice(false, true)
      replay.n_step: choice(1, 3, 5)
      agent.double_dqn: choice(false, true)
      optimizer.lr: tag(log, interval(3e-4, 1e-2))
      target_update.tau: tag(log, interval(0.01, 0.5))   # per iteration
      exploration.decay_steps: choice(1000, 2500, 5000, 10000)   # env steps
      exploration.end: choice(0.01, 0.05)
      agent.batch_size: choice(32, 64, 128)
      agent.learning_starts: choice(250, 500, 1000)
      agent.gamma: choice(0.98, 0.99)
      eval.every_env_steps: choice(1000, 2500, 5000)
