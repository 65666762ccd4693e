# IQN (Dabney, Ostrovski, Silver & Munos 2018, "Implicit Quantile Networks for Distributional RL"):
# quantiles at sampled fractions tau through a cosine embedding of tau between the network's torso and
# head; the quantile Huber loss with kappa (its own: the `loss` group must stay at its default).
# Values: the paper's (sec. 4 and appendix), Dopamine's names for them.
_target_: dqnrepro.learners.iqn.IQNLearner
num_tau_samples: 64          # N, the prediction's fractions per transition
num_tau_prime_samples: 64    # N', the target's
num_quantile_samples: 32     # K of the paper: fractions that estimate Q to choose an action
quantile_embedding_dim: 64   # n, cosines cos(pi i tau), i = 0..n-1 (Dopamine: i = 1..n)
kappa: 1.0
