# Uniform experience replay (Mnih et al. 2015): ring buffer of the last `capacity` transitions per agent.
_target_: dqnrepro.replay.UniformReplay
capacity: 100_000   # transitions per agent
n_step: 1           # >1: n-step returns (Sutton 1988; Rainbow, Hessel et al. 2018), cut at episode ends
