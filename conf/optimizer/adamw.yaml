# AdamW (Loshchilov & Hutter 2019); the seed paper's optimiser with amsgrad=true.
_target_: torch.optim.AdamW
_partial_: true
lr: 1.0e-4
weight_decay: 0.01
amsgrad: false
foreach: true
# fused: true is 2-4x faster per step on this CPU (torch 2.13) but, set with foreach off, it changed
# learning on CartPole: cartpole_tuned seeds 0-4 solved 0/5 instead of 5/5 (docs/performance.md).
