# @package _global_
# Rainbow ablation variant: minus the distributional value (an expected-value head, DQN's Huber loss;
# Hessel et al. 2018 sec. 4: "no distributional" learns the mean alone).
defaults:
  - override /learner: dqn
