# Adam (Kingma & Ba 2015).
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
eps: 1.0e-8
amsgrad: false
foreach: true
# fused: true is 2-4x faster per step on this CPU (torch 2.13) but, set with foreach off, it changed
# learning on CartPole: cartpole_tuned seeds 0-4 solved 0/5 instead of 5/5 (docs/performance.md).
