# Rewards stored as the environment gives them.
_target_: dqnrepro.reward_clip.NoClip
