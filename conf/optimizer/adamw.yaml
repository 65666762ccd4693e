# AdamW (Loshchilov & Hutter 2019); the seed paper's optimiser with amsgrad=true.
_target_: dqnrepro.optimizers.AdamW   # torch.optim.AdamW, bit for bit, without its per-call overhead
_partial_: true
lr: 1.0e-4
weight_decay: 0.01
amsgrad: false
fused: true                 # one kernel per step (2-4x faster than foreach on this CPU); foreach agrees
                            # with it to ~1e-7 per step, then DQN's own dynamics amplify that (docs/performance.md)
