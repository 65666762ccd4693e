# RMSProp as DQN ports use it for Nature's settings (centered, lr 2.5e-4; alpha = squared-gradient momentum 0.95).
_target_: dqnrepro.fast.optimizers.RMSprop   # torch.optim.RMSprop, bit for bit, on a preallocated buffer
_partial_: true
lr: 2.5e-4
alpha: 0.95
eps: 0.01
momentum: 0.0
centered: true
foreach: true               # RMSprop has no fused kernel; foreach batches its tensor ops
