# DQN (Mnih et al. 2015): expected-value Q-learning on the `loss` group's loss (Huber by default);
# Double DQN's target with agent.double_dqn=true (van Hasselt et al. 2016).
# The shared settings come from agent.* (gamma, double_dqn, bootstrap_on_truncation, gradient
# clipping) and the optimizer, lr_schedule, loss and network groups, passed at build time; this file
# holds only what is the learner's own (DQN has nothing more).
_target_: dqnrepro.learners.dqn.DQNLearner
