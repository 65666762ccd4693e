# Root config of `python -m dqnrepro.train`. Pick one option per component group on the command line:
#   python -m dqnrepro.train +experiment=cartpole optimizer=rmsprop network=dueling_mlp num_seeds=10
# Presets live in conf/experiment/ and are added with `+experiment=<name>` (never listed here).
# A group option named on the command line starts from its own YAML (a preset's settings for that
# group do not carry over); `group.key=value` on the command line still applies on top.
defaults:
  - network: mlp
  - replay: uniform
  - exploration: linear
  - target_update: hard
  - reward_clip: none
  - loss: huber
  - optimizer: adam
  - lr_schedule: constant
  - learner: dqn
  - env: cartpole
  - override hydra/launcher: joblib   # multirun (-m): parallel processes, as many as the machine's cores
  - override hydra/job_logging: dqnrepro   # train.log in the job's folder: what the job says (console.py)
  - _self_

experiment_name: default   # MLflow experiment; every preset sets its own
study: null                # groups the runs of one launch; null: <experiment_name>-<YYYYmmdd-HHMMSS>
seed: 0                    # root seed of the first agent; agent k uses seed + k
num_seeds: 1               # K independent agents trained together in this process
population_size: null      # S <= K trained at once (null: all K); when one finishes, the next seed takes its
                           # row, so every row stays busy to the end (each agent on its own clocks)
device: cpu                # cpu | cuda | cuda:N
torch_threads: 1           # 1 is fastest for small networks on a few cores (docs/performance.md)
flush_denormal: true       # CPU: treat floats below 1e-38 as 0; Adam's tiny second moments otherwise slow
                           # every op on them (docs/performance.md measures it)
precision: fp32            # fp32 | bf16: the learner's minibatch products in bfloat16 (AMX or AVX512-BF16 CPUs,
                           # GPUs), fp32 weights, optimiser and losses; opt-in: it changes what is learned
fast_paths: true           # the hand-written backward, the flat optimisers and MLflow's own process
                           # (src/dqnrepro/fast/); false: the plain torch / MLflow paths they are tested against
tracking_uri: null         # null: sqlite:///<cwd>/mlflow.db; MLFLOW_TRACKING_URI wins over this key
output_dir: null           # checkpoints and per-agent files; null: this job's Hydra folder
objective: iqm             # what a job returns to a sweeper: iqm | mean of its seeds' final greedy evals
                           # (maximise), or unsolved_then_core_s: seeds not solved + core-s per solved
                           # seed / 10^4 (minimise; docs/sweeps.md)
ray_accept_exposure: false # hydra/launcher=ray_local: Ray listens on every address; without this, such a
                           # sweep runs only inside a loopback-only network namespace (unshare -n)
plan: false                # true: compose and check every job, time a few-second pilot of each distinct one,
                           # print the launch's estimated wall time and memory, then exit having written nothing
smoke: false               # true: any preset cut to seconds (300 env steps, a 2k replay, 150-step episodes, one
                           # eval episode) to check that it runs; never a result (config.smoke)
max_memory_fraction: 0.8   # refuse a job whose estimated memory (replay, networks, optimiser) exceeds
                           # this share of the memory available (MemAvailable or the cgroup's limit)
resume: null               # continue a stopped job: a checkpoint.pt path, an MLflow run id of it, or auto
                           # (the newest unfinished checkpoint of this config under outputs/, multirun/ and the
                           # fixed part of hydra.run.dir / hydra.sweep.dir; output_dir alone when it is given)

checkpoint:                # <output_dir>/checkpoint.pt: the whole population, enough to continue exactly;
  every_env_steps: 10_000  # also written on SIGTERM, SIGINT and SIGUSR2 (null: only then)

budget:                    # per agent; whichever is reached first ends that agent
  env_steps: 50_000
  episodes: null
  stop_when_solved: false  # true: an agent ends at its first periodic greedy eval >= stop_score
  stop_score: null         # null: env.solved_score; higher (CartPole: 500): fewer stops on a lucky eval
  confirm_episodes: 0      # > 0: a periodic eval at stop_score stops the agent only if the same policy
                           # reaches it again over this many fresh episodes (0: it stops at once)

agent:
  gamma: 0.99
  batch_size: 64
  learning_starts: 1_000        # env steps before the first update (and at least batch_size stored)
  train_every: 1                # env steps between learning phases
  gradient_steps: 1             # gradient updates per learning phase
  double_dqn: false             # Double DQN target (van Hasselt et al. 2016)
  bootstrap_on_truncation: true # a time-limit cut bootstraps from the true last state
  grad_clip_value: null         # clip each gradient element to [-v, v]
  grad_clip_norm: 10.0          # clip each agent's gradient norm

eval:
  episodes: 10                  # greedy episodes at the end of each agent's budget
  epsilon: 0.0
  every_env_steps: null         # also evaluate periodically (env steps); null: only at the end
  envs: 1                       # envs per agent playing its evaluation episodes at once (one forward per
                                # step for all; env i plays episodes i, i + envs, ...); 1: one at a time
  keep_best: false              # true: seed<N>/best_policy.pt, the policy at its best periodic evaluation (a
                                # second MLflow model, best_policy); needs every_env_steps
  video: false                  # a GIF of each agent's first final-evaluation episode(s), in seed<N>/ and MLflow
  video_episodes: 1             # how many of those episodes
  video_max_frames: 1_000       # frames per video at most (a longer episode's video stops there)
  video_max_width: 320          # pixels; larger frames are scaled down, tiny ones (MinAtar's 10x10) up

divergence:                     # an agent whose numbers stop being finite is FAILED alone; the others go on
  check_every_env_steps: null   # check its weights every N env steps; null: its loss and Q-value at every
                                # logging window (so logging.train_every_env_steps decides when)

debug:                          # fault injection, for tests of what happens when an agent diverges
  nan_weights_at_env_step: null # at this env step, agent `nan_agent`'s weights become NaN
  nan_agent: 0

logging:
  train_every_env_steps: 1_000  # interval of train/* metrics (env steps)
  flush_every_s: 10             # seconds between batched MLflow writes
  server_wait_s: 60             # a tracking server down at the end: retry this long, then save to unsent.json
  locked_store_wait_s: 60       # a local SQLite store locked by another process: retry this long, then stop
  progress: true                # progress bar
  mlflow: true                  # false: no MLflow runs at all (what benchmarks compare tracking against)
  mlflow_process: auto          # separate: MLflow's client in a process of its own, imported while the job starts; inline; auto: separate unless MLflow is imported already

hydra:
  callbacks:
    mlflow_sweep:                # multirun: MLflow store, experiment and parent run created before any job
      _target_: dqnrepro.sweep.SweepCallback
  job:
    chdir: false                # keep the user's folder; every path is made absolute at start-up
  output_subdir: null           # .hydra/ is written by the job once it is accepted (dqnrepro.hydra_folder)
  run:
    dir: outputs/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
