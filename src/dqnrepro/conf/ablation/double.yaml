# @package _global_
# Ablation variant: + Double DQN target (van Hasselt, Guez & Silver 2016).
agent:
  double_dqn: true
