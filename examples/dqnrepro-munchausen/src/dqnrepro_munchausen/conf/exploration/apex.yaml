# Ape-X's ladder of epsilons (Horgan et al. 2018): env i of an agent's E envs explores with
# epsilon_i = base ** (1 + alpha * i / (E - 1)), fixed over time; use it with env.num_envs > 1
# (one env explores with epsilon = base).
_target_: dqnrepro_munchausen.components.ApeXEpsilons
base: 0.4
alpha: 7.0
