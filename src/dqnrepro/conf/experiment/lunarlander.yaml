# @package _global_
# LunarLander-v3 (land between the flags; solved: greedy eval >= 200, Gymnasium's reward_threshold)
# within 200k env steps per agent: RL Zoo's DQN values (`lunarlander_rlzoo`) with four envs per agent,
# two updates per iteration (half RL Zoo's update per env step), lr 2.69e-4, epsilon 1 -> 0.1 over
# 25k env steps, and the agent stopped at its first periodic greedy eval (10 episodes every 10k
# env steps) of 250 or more: LunarLander's greedy returns swing by +-70 from one set of episodes to the
# next, so it stops with a margin over 200, and a solved agent is not trained on into a collapse.
# Found by an Optuna search (conf/hparams_search/lunarlander_solve_cost.yaml: four-seed trials on
# seeds 700-703, stopped when solved, objective seeds unsolved then core-seconds per solved seed;
# benchmarks/results/lunarlander_search.md has every trial): 14 trials in two pieces, ~74 min of both
# cores (AMD EPYC), 4 of them queued by hand; the best, trial 12 (TPE's), solved 4/4 (final evals
# 251.2, 244.9, 220.3, 252.3) at 236 core-seconds per solved seed; RL Zoo's lr 6.3e-4 at the same
# rate 3/4; dueling with 3-step returns 2/4; fewer than an update per 8 env steps at most 2/4.
# Checked once on the zoo's seeds 1000-1009, never used in the search (`make zoo`, docs/zoo.md; AMD
# EPYC, 2 cores, 2026-12-23): 9/10 solved (95% Wilson interval 60-98%), final evals 134.6, 219.6,
# 268.0, 244.5, 224.1, 279.6, 260.9, 232.9, 228.2, 238.9, IQM 238.3 [213.3, 256.9] (RL Zoo's one run
# of v2 at 100k steps: 154.4); median 175k env steps, 1,226 s for the ten (two jobs of five at once).
#   python -m dqnrepro.train +experiment=lunarlander num_seeds=10
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-23): about 4.6 min (between 20 s and 5.1 min) (python -m dqnrepro.train +experiment=lunarlander).
defaults:
  - lunarlander_rlzoo

experiment_name: lunarlander

env:
  num_envs: 4                 # envs per agent: one forward over four observations per iteration

budget:
  env_steps: 200_000          # per agent, at most
  stop_when_solved: true
  stop_score: 250             # the periodic eval that stops the agent: a margin of 50 over "solved"

eval:
  episodes: 10
  every_env_steps: 10_000

exploration:
  decay_steps: 25_000         # env steps (every env of the agent counts)

optimizer:
  lr: 0.0002691596616231414   # the trial's value, unrounded: the check ran these exact settings

agent:
  train_every: 1              # env steps: a learning phase every iteration (four env steps)
  gradient_steps: 2           # updates per phase: half an update per env step
