# AdamW (Loshchilov & Hutter 2019); the seed paper's optimiser with amsgrad=true.
_target_: dqnrepro.fast.optimizers.AdamW   # torch.optim.AdamW, bit for bit, without its per-call overhead
_partial_: true
lr: 1.0e-4
weight_decay: 0.01
amsgrad: false
fused: true                 # one kernel per step (faster than foreach: docs/performance.md); foreach agrees
                            # with it to ~1e-7 per step, then DQN's own dynamics amplify that (docs/performance.md)
