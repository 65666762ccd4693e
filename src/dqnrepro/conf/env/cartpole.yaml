# Gymnasium CartPole-v1: +1 per step, truncated at 500 steps.
_target_: dqnrepro.envs.EnvSpec
id: CartPole-v1
success_score: 500     # an episode succeeds at the env's maximum score (the seed paper's "reached 500")
solved_score: 475      # Gymnasium's reward_threshold for a greedy evaluation
max_episode_steps: null
num_envs: 1            # E, the envs each agent acts in at once (budgets and periods sum them)
