# C51 with CartPole's support: rewards are +1 per step, so returns lie in [0, 1 / (1 - gamma)] = [0, 100]
# for gamma 0.99. Its own option (not preset keys) so that a variant choosing learner=dqn (the Rainbow
# ablation's no_distributional) carries none of C51's keys over. See c51.yaml.
_target_: dqnrepro.learners.c51.C51Learner
num_atoms: 51
v_min: 0.0
v_max: 100.0
