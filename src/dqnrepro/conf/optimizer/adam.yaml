# Adam (Kingma & Ba 2015).
_target_: dqnrepro.fast.optimizers.Adam   # torch.optim.Adam, bit for bit, without its per-call overhead
_partial_: true
lr: 1.0e-3
eps: 1.0e-8
amsgrad: false
fused: true                 # one kernel per step (faster than foreach: docs/performance.md); foreach agrees
                            # with it to ~1e-7 per step, then DQN's own dynamics amplify that (docs/performance.md)
