# A chain of 5 states, 100 steps an episode, each action swapped with probability 0.1 (Strens 2000's
# chain): forward pays 1 a step only at the far end, back 0.2 at once. Always forward earns about 65, always
# back 18. From the dqnrepro-munchausen plugin.
_target_: dqnrepro.envs.EnvSpec
id: dqnrepro_munchausen/Chain-v0
success_score: 55
solved_score: 55
max_episode_steps: 100
