# @package _global_
# Rainbow ablation variant: minus the dueling architecture (one stream per atom).
network:
  dueling: false
