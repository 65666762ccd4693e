# Polyak averaging, target <- tau * online + (1 - tau) * target, every `every_env_steps` env steps.
_target_: dqnrepro.target_update.SoftUpdate
tau: 0.005
every_env_steps: 1
