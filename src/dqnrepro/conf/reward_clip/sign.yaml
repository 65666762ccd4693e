# Stored rewards reduced to their sign {-1, 0, +1} (Mnih et al. 2015).
_target_: dqnrepro.reward_clip.SignReward
