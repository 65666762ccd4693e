# Dueling Q-network (Wang et al. 2016): shared trunk, value and advantage streams, Q = V + A - mean(A).
_target_: dqnrepro.networks.DuelingMLP
hidden_sizes: [128]
stream_size: 128
activation: relu
