# A fixed epsilon.
_target_: dqnrepro.exploration.ConstantEpsilon
value: 0.1
