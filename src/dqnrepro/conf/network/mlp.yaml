# Fully connected Q-network (one stacked copy per agent).
_target_: dqnrepro.networks.MLP
hidden_sizes: [128, 128]
activation: relu   # relu | tanh | elu | gelu | silu
dueling: false     # true: the last hidden layer becomes value and advantage streams (Wang et al. 2016)
noisy: false       # true: noisy linear layers with factorised Gaussian noise (Fortunato et al. 2018)
sigma0: 0.5        # their initial noise scale sigma0 / sqrt(fan_in) (the paper's 0.5)
layer_norm: false  # true: LayerNorm after each hidden layer, before its activation (PQN, Gallici et al. 2024)
