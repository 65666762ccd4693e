# The optimiser's lr throughout (DQN, Mnih et al. 2015): no scheduler at all, so nothing runs per update.
_target_: dqnrepro.learners.constant_lr
_partial_: true
