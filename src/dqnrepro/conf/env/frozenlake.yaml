# Gymnasium's FrozenLake-v1, 4x4, slippery (each move goes sideways with probability 2/3): 16 discrete
# states, observed as a one-hot vector of 16 (envs.flat_observations); reward 1 at the goal, 0 otherwise;
# truncated at 100 steps. The best policy reaches the goal about 74% of the time.
_target_: dqnrepro.envs.EnvSpec
id: FrozenLake-v1
success_score: 1       # the goal reached
solved_score: 0.7      # Gymnasium's reward_threshold for a greedy evaluation (a mean over its episodes)
max_episode_steps: null
num_envs: 1
