# @package _global_
# Ablation variant: + proportional prioritized replay (Schaul et al. 2016), alpha 0.6, beta 0.4 -> 1
# over the whole budget; the experiment's replay capacity is kept.
defaults:
  - override /replay: prioritized
replay:
  beta_steps: ${budget.env_steps}
