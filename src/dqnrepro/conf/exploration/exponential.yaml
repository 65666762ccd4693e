# eps = end + (start - end) * exp(-env_step / decay_steps): the seed paper's (PyTorch tutorial's) schedule.
_target_: dqnrepro.exploration.ExponentialDecay
start: 0.9
end: 0.05
decay_steps: 1_000   # env steps
