# @package _global_
# Rainbow ablation variant: minus noisy networks, exploring epsilon-greedily instead with the `linear`
# option's schedule (1.0 -> 0.05 over the first 10k env steps: the `cartpole` preset's). MinAtar's
# ablation uses no_noisy_minatar.
defaults:
  - override /exploration: linear
network:
  noisy: false
