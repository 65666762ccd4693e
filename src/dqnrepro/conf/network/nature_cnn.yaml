# Nature DQN's network (Mnih et al. 2015, Methods): input 84x84x4 (stacked grey frames, uint8 scaled
# by 1/255), conv 32 8x8 stride 4, conv 64 4x4 stride 2, conv 64 3x3 stride 1, fc 512, ReLU throughout.
_target_: dqnrepro.networks.ConvQNetwork
conv_layers: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]   # [out_channels, kernel, stride]
hidden_size: 512
activation: relu
input_scale: 0.00392156862745098   # 1/255
channels_last: false
dueling: false     # true: fc 512 value and advantage streams (Wang et al. 2016's Atari network)
noisy: false       # true: noisy linear layers with factorised Gaussian noise (Fortunato et al. 2018)
sigma0: 0.5        # their initial noise scale sigma0 / sqrt(fan_in) (the paper's 0.5)
layer_norm: false  # true: LayerNorm after each hidden layer, before its activation (PQN, Gallici et al. 2024)
