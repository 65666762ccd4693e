# Squared TD error.
_target_: dqnrepro.losses.MSELoss
