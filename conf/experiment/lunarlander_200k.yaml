# @package _global_
# LunarLander-v3 for 200k env steps, aiming at 200 (Gymnasium's "solved"): the `lunarlander` preset
# with twice the budget and its exploration and replay scaled with it. Not checked on any seed yet
# (`make zoo` trains it on seeds 1000-1009).
#   python -m dqnrepro.train +experiment=lunarlander_200k num_seeds=10
defaults:
  - lunarlander

experiment_name: lunarlander_200k

budget:
  env_steps: 200_000

replay:
  capacity: 100_000

exploration:
  decay_steps: 24_000
