# The seed paper's rule: a soft update every env step plus a hard copy every `period` episodes.
_target_: dqnrepro.target_update.SoftAndHardUpdate
tau: 0.005
every_env_steps: 1
period: 1_000
unit: episodes
