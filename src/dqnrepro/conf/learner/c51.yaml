# C51 (Bellemare, Dabney & Munos 2017, "A Distributional Perspective on Reinforcement Learning"): the
# return distribution over num_atoms fixed atoms in [v_min, v_max], the projected n-step target, a
# cross-entropy loss (its own: the `loss` group must stay at its default). Double DQN's action
# selection with agent.double_dqn=true (as Rainbow, Hessel et al. 2018). Atari values: the paper's.
_target_: dqnrepro.learners.c51.C51Learner
num_atoms: 51      # Bellemare et al. 2017 sec. 5; Rainbow Table 1
v_min: -10.0       # the paper's support [-10, 10] for clipped Atari rewards
v_max: 10.0
