# @package _global_
# Ablation variant: + Dueling network (Wang et al. 2016): the experiment's network, its last hidden
# layer split into value and advantage streams.
network:
  dueling: true
