# Adam (Kingma & Ba 2015).
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
eps: 1.0e-8
amsgrad: false
fused: true                 # one kernel for all parameters (CPU and CUDA): 3-4x faster than foreach here
