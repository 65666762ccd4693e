# @package _global_
# Ablation variant: Double + Dueling + prioritized replay + 3-step returns together.
defaults:
  - override /replay: prioritized
agent:
  double_dqn: true
network:
  dueling: true
replay:
  beta_steps: ${budget.env_steps}
  n_step: 3
