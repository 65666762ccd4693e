# @package _global_
# Ablation variant: the experiment as it is (DQN, Mnih et al. 2015).
