# Stored rewards clipped to [low, high] (Dopamine's reading of DQN's reward clipping).
_target_: dqnrepro.reward_clip.ClipReward
low: -1.0
high: 1.0
