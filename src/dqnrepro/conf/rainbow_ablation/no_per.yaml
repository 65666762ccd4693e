# @package _global_
# Rainbow ablation variant: minus prioritized replay (uniform sampling, the same capacity and 3-step
# returns).
defaults:
  - override /replay: uniform
replay:
  n_step: 3
