# @package _global_
# Ablation variant: + 3-step returns (Sutton 1988; n = 3 as in Rainbow, Hessel et al. 2018).
replay:
  n_step: 3
