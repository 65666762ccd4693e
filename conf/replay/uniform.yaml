# Uniform experience replay (Mnih et al. 2015): ring buffer of the last `capacity` transitions per agent.
_target_: dqnrepro.replay.UniformReplay
capacity: 100_000   # transitions per agent
