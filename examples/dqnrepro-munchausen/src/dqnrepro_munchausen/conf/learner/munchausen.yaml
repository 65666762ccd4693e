# Munchausen-DQN (Vieillard, Pietquin & Geist 2020): DQN's target plus alpha * clip(tau log pi(a|s), l0, 0),
# bootstrapped softly; the paper's alpha, tau and l0. From the dqnrepro-munchausen plugin.
_target_: dqnrepro_munchausen.components.MunchausenLearner
alpha: 0.9
tau: 0.03
l0: -1.0
