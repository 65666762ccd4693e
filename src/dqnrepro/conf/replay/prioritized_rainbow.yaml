# Rainbow's replay (Hessel et al. 2018, Table 1): proportional prioritized replay (see prioritized.yaml)
# with alpha 0.5 and beta 0.4 -> 1 over the whole budget, 3-step returns. Its own option (not preset
# keys) so that a variant choosing replay=uniform (the Rainbow ablation's no_per) carries none of PER's
# keys over.
_target_: dqnrepro.replay.PrioritizedReplay
capacity: 100_000   # transitions per agent
n_step: 3
alpha: 0.5
beta_start: 0.4
beta_steps: ${budget.env_steps}
eps: 1.0e-6
