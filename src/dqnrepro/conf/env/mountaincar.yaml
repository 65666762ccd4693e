# Gymnasium MountainCar-v0: -1 per step until the car reaches the flag, truncated at 200 steps.
_target_: dqnrepro.envs.EnvSpec
id: MountainCar-v0
success_score: -110    # Gymnasium's reward_threshold
solved_score: -110
max_episode_steps: null
num_envs: 1            # E, the envs each agent acts in at once (budgets and periods sum them)
