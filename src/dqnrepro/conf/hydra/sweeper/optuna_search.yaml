# Optuna (>= 3) driven by dqnrepro's Hydra sweeper (src/hydra_plugins/dqnrepro_optuna_sweeper).
_target_: hydra_plugins.dqnrepro_optuna_sweeper.optuna_sweeper.OptunaSweeper
direction: maximize
study_name: null           # null: Optuna names it (set one to resume)
storage: null              # an RDB URL, e.g. sqlite:///optuna.db, for a resumable study
n_trials: 20
n_jobs: 1                  # trials launched together (in parallel by the launcher)
sampler: tpe               # tpe | random
seed: 0
params: {}
