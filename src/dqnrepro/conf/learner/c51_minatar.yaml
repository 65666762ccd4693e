# C51 with the MinAtar support of Obando-Ceron & Castro 2021 ("Revisiting Rainbow", their gin files):
# 51 atoms on [-100, 100] (MinAtar's rewards are not clipped). Its own option so that learner=dqn
# (the Rainbow ablation's no_distributional) carries none of C51's keys over. See c51.yaml.
_target_: dqnrepro.learners.c51.C51Learner
num_atoms: 51
v_min: -100.0
v_max: 100.0
