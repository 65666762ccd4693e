# QR-DQN (Dabney, Rowland, Bellemare & Munos 2018, "Distributional RL with Quantile Regression"):
# num_quantiles values at the fixed fractions (2i + 1) / 2N, the quantile Huber loss with kappa (its
# own: the `loss` group must stay at its default). Atari values: the paper's (QR-DQN-1).
_target_: dqnrepro.learners.qr.QRLearner
num_quantiles: 200  # Dabney et al. 2018a sec. 5 (N = 200)
kappa: 1.0          # QR-DQN-1; 0 gives the plain quantile loss (QR-DQN-0)
