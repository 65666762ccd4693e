# @package _global_
# The search behind `lunarlander`: LunarLander-v3 within 200k env steps per agent, the DQN family with
# a replay (Double DQN always; dueling, n-step), envs per agent and updates per iteration, width, batch,
# lr, the hard target's period, exploration, replay capacity and the periodic eval's stopping score,
# every trial stopped when solved. Four seeds per trial, 700-703, in one process (K = 4), none of the
# zoo's 1000-1009; the objective `unsolved_then_core_s`, minimised: seeds whose final greedy eval (10
# episodes) stays below 200 first, then core-seconds per solved seed, its evaluations included.
# Left out to keep a trial within minutes: more than half an update per env step (RL Zoo's one per env
# step costs ~2x a half, docs/performance.md), the C51 learner (its support is a per-task choice) and lr schedules.
#   python -m dqnrepro.train -m +experiment=lunarlander_rlzoo +hparams_search=lunarlander_solve_cost
# The study lives in benchmarks/results/lunarlander_solve_cost.db (committed): the same command from the
# project's root resumes it and adds n_trials trials; a trial cut off mid-way stays RUNNING and is not
# counted. Its trials, their costs and the check on the zoo's seeds: benchmarks/results/lunarlander_search.md.
defaults:
  - override /hydra/sweeper: optuna_search

seed: 700
num_seeds: 4
objective: unsolved_then_core_s
budget:
  env_steps: 200_000
  stop_when_solved: true
eval:
  episodes: 10
  every_env_steps: 10_000
agent:
  train_every: 1               # env steps: a learning phase every iteration (E env steps)
  learning_starts: 1_000
  double_dqn: true
logging:
  mlflow: false                # trials are many; the check on the zoo's seeds is what is logged
  progress: false
checkpoint:
  every_env_steps: null

hydra:
  sweeper:
    direction: minimize
    study_name: lunarlander_solve_cost
    storage: sqlite:///benchmarks/results/lunarlander_solve_cost.db
    n_trials: 12               # a piece of ~1 h (plan=true); run again to add 12 more
    n_jobs: 2                  # two trials at a time, one per core
    sampler: tpe
    seed: 0
    params:
      env.num_envs: choice(4, 8, 16)
      agent.gradient_steps: choice(1, 2)        # per iteration: 1/16 to 1/2 update per env step
      agent.batch_size: choice(64, 128, 256)
      network.hidden_sizes: choice([128,128], [256,256])
      network.dueling: choice(false, true)
      replay.n_step: choice(1, 3, 5)
      replay.capacity: choice(50000, 100000, 200000)   # transitions per agent
      optimizer.lr: tag(log, interval(1e-4, 2e-3))
      target_update.period: choice(250, 1000, 2500)    # env steps
      exploration.decay_steps: choice(10000, 25000, 50000)   # env steps
      exploration.end: choice(0.01, 0.05, 0.1)
      agent.gamma: choice(0.99, 0.995)
      budget.stop_score: choice(200, 225, 250)          # a periodic eval at this stops the agent
