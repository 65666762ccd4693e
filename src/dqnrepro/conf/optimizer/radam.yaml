# RAdam (Liu et al. 2020), PQN's optimiser (Gallici et al. 2024).
_target_: dqnrepro.fast.optimizers.RAdam   # torch.optim.RAdam, bit for bit, without its per-call overhead
_partial_: true
lr: 2.5e-4
eps: 1.0e-8
weight_decay: 0.0
decoupled_weight_decay: false
foreach: true               # torch has no fused RAdam; foreach is ~5x faster than the for-loop from ~1e5
                            # parameters (about even below; CPU); each is bit for bit torch's of the same setting
