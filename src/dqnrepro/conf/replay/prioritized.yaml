# Proportional prioritized replay (Schaul, Quan, Antonoglou & Silver 2016): sample transition i with
# probability p_i^alpha / sum_j p_j^alpha, p_i = |TD error| + eps; importance-sampling weights with beta
# annealed from beta_start to 1 over beta_steps env steps. The paper's Atari values: alpha 0.6, beta 0.4.
_target_: dqnrepro.replay.PrioritizedReplay
capacity: 100_000   # transitions per agent
n_step: 1           # >1: n-step returns, cut at episode ends
alpha: 0.6
beta_start: 0.4
beta_steps: 100_000 # env steps
eps: 1.0e-6
