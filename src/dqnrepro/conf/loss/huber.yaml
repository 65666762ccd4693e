# Huber loss on the TD error (delta 1 = DQN's error clipping to [-1, 1]; PyTorch's smooth L1).
_target_: dqnrepro.losses.HuberLoss
delta: 1.0
