# @package _global_
# Rainbow ablation variant: the preset as it is, all six ingredients (Hessel et al. 2018).
