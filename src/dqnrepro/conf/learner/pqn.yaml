# PQN (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning"): Q(lambda) returns over each
# rollout, regressed on in epochs of minibatches; no replay memory (it learns from replay=rollout) and no
# target network (target_update's copies are never read). Use it with network.layer_norm=true, the
# paper's stabiliser. Its shared settings come from agent.* (gamma, bootstrap_on_truncation, gradient
# clipping) and the optimizer, lr_schedule, loss and network groups; presets: cartpole_pqn, minatar_pqn.
_target_: dqnrepro.learners.pqn.PQNLearner
q_lambda: 0.65     # lambda of the returns: 0 = one-step Q-learning targets, 1 = Monte Carlo to the rollout's end
