# @package _global_
# Rainbow ablation variant: minus Double Q-learning (the next action chosen by the target network).
agent:
  double_dqn: false
