# Gymnasium 1.x's Taxi-v4 (Dietterich 2000): 500 discrete states, observed as a one-hot vector of 500
# (envs.flat_observations); -1 per step, +20 for delivering the passenger, -10 for an illegal pick-up
# or drop-off; truncated at 200 steps.
_target_: dqnrepro.envs.EnvSpec
id: Taxi-v4
success_score: 0       # an episode succeeds when the passenger is delivered within ~20 steps, no illegal move
solved_score: 8        # Gymnasium's reward_threshold for a greedy evaluation
max_episode_steps: null
num_envs: 1
