# No epsilon-greedy exploration (epsilon 0): for noisy networks (network.noisy=true), which explore
# through their own noise (Fortunato et al. 2018; Rainbow, Hessel et al. 2018).
_target_: dqnrepro.exploration.ConstantEpsilon
value: 0.0
