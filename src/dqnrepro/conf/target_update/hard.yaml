# Copy the online weights into the target network every `period` units (Mnih et al. 2015).
_target_: dqnrepro.target_update.HardUpdate
period: 1_000
unit: env_steps   # env_steps | episodes (the seed paper counts episodes)
