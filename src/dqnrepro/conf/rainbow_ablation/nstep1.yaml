# @package _global_
# Rainbow ablation variant: minus multi-step returns (n = 1).
replay:
  n_step: 1
