# @package _global_
# Rainbow ablation variant for MinAtar: minus noisy networks, exploring epsilon-greedily instead with
# Dopamine's schedule (what Obando-Ceron & Castro 2021 ran): 1.0 -> 0.01 over 250k frames after the
# 1,000 frames before learning.
defaults:
  - override /exploration: linear
network:
  noisy: false
exploration:
  start: 1.0
  end: 0.01
  decay_steps: 250_000
  warmup_steps: 1_000
