# @package _global_
# LunarLander-v3 for 200k env steps, aiming at 200 (Gymnasium's "solved"): the `lunarlander_rlzoo` preset
# with twice the budget and its exploration and replay scaled with it. Checked once, untuned, on the
# zoo's seeds 1000-1009 (docs/zoo.md): IQM of the final greedy evals 207.5 (at or above 200), 6/10
# seeds at 200 or more, mean 40.9: one seed collapsed to -1,261.7 and one ended at -114.2, so "solves
# every seed" it does not; the 100k preset's IQM is 191.6. `lunarlander`, searched at the same
# budget with stop_when_solved, replaces it in the zoo.
#   python -m dqnrepro.train +experiment=lunarlander_200k num_seeds=10
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-23): about 10.8 min (python -m dqnrepro.train +experiment=lunarlander_200k).
defaults:
  - lunarlander_rlzoo

experiment_name: lunarlander_200k

budget:
  env_steps: 200_000

replay:
  capacity: 100_000

exploration:
  decay_steps: 24_000
