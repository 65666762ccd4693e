# Dueling Q-network (Wang et al. 2016, "Dueling Network Architectures for Deep RL"): the MLP's last
# hidden layer split into a value and an advantage stream (as wide as that layer), Q = V + A - mean(A).
# Any network becomes dueling with network.dueling=true.
_target_: dqnrepro.networks.MLP
hidden_sizes: [128, 128]
activation: relu
dueling: true
noisy: false       # true: noisy linear layers with factorised Gaussian noise (Fortunato et al. 2018)
sigma0: 0.5        # their initial noise scale sigma0 / sqrt(fan_in) (the paper's 0.5)
layer_norm: false  # true: LayerNorm after each hidden layer, before its activation (PQN, Gallici et al. 2024)
