# Boltzmann (softmax) exploration: action a with probability softmax(Q(s, .) / T)_a, the temperature T
# linear from start to end over decay_steps env steps (after warmup_steps). T is in the units of Q: a
# temperature well below the gaps between an env's action values is nearly greedy, one well above them
# nearly uniform. Logged as train/temperature.
_target_: dqnrepro.exploration.Boltzmann
start: 1.0
end: 0.05
decay_steps: 10000
warmup_steps: 0
