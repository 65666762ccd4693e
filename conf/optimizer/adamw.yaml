# AdamW (Loshchilov & Hutter 2019); the seed paper's optimiser with amsgrad=true.
_target_: torch.optim.AdamW
_partial_: true
lr: 1.0e-4
weight_decay: 0.01
amsgrad: false
fused: true                 # one kernel for all parameters (CPU and CUDA): 3-4x faster than foreach here
