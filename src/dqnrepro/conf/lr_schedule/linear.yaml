# lr annealed linearly from the optimiser's lr to end_factor x lr over total_iters gradient updates
# (counted in updates, not env steps), then held: late updates stop undoing a learned policy.
_target_: torch.optim.lr_scheduler.LinearLR
_partial_: true
start_factor: 1.0
end_factor: 0.1
total_iters: 50_000         # gradient updates
