# Fully connected Q-network (one stacked copy per agent).
_target_: dqnrepro.networks.MLP
hidden_sizes: [128, 128]
activation: relu   # relu | tanh | elu | gelu | silu
dueling: false     # true: the last hidden layer becomes value and advantage streams (Wang et al. 2016)
