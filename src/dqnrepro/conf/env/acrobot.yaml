# Gymnasium Acrobot-v1: -1 per step until the tip swings up, truncated at 500 steps.
_target_: dqnrepro.envs.EnvSpec
id: Acrobot-v1
success_score: -100    # Gymnasium's reward_threshold (there is no fixed maximum)
solved_score: -100
max_episode_steps: null
num_envs: 1            # E, the envs each agent acts in at once (budgets and periods sum them)
