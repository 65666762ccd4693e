# MinAtar's DQN network (Young & Tian 2019, examples/dqn.py): conv 16 3x3 stride 1 on the 10x10xC
# state (channels last, 0/1 values), fc 128, ReLU.
_target_: dqnrepro.networks.ConvQNetwork
conv_layers: [[16, 3, 1]]   # [out_channels, kernel, stride]
hidden_size: 128
activation: relu
input_scale: 1.0
channels_last: true
dueling: false     # true: fc 128 value and advantage streams (Wang et al. 2016)
noisy: false       # true: noisy linear layers with factorised Gaussian noise (Fortunato et al. 2018)
sigma0: 0.5        # their initial noise scale sigma0 / sqrt(fan_in) (the paper's 0.5)
layer_norm: false  # true: LayerNorm after each hidden layer, before its activation (PQN, Gallici et al. 2024)
