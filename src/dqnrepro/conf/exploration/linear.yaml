# Linear decay (Mnih et al. 2015: 1.0 -> 0.1 over the first 1M frames), after an optional warm-up at `start`.
_target_: dqnrepro.exploration.LinearDecay
start: 1.0
end: 0.05
decay_steps: 10_000   # env steps
warmup_steps: 0       # env steps at `start` before the decay begins
