# Gymnasium LunarLander-v3 (Box2D; the optional extra `box2d`, which make install includes): 8 state
# numbers, 4 actions; +100..140 for landing, -100 for a crash, leg contact +10 each, engine use costs
# fuel; truncated at 1,000 steps. RL Zoo's published numbers are for v2, which v3 replaced (v3 fixes
# the wind's determinism and the legs' contact, Gymnasium 1.0's notes).
_target_: dqnrepro.envs.EnvSpec
id: LunarLander-v3
success_score: 200     # Gymnasium's reward_threshold
solved_score: 200
max_episode_steps: null
num_envs: 1            # E, the envs each agent acts in at once (budgets and periods sum them)
