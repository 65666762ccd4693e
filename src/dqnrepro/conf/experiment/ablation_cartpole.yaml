# @package _global_
# The ablation study on CartPole-v1: the `cartpole_corrected` preset (the seed paper's DQN, corrected)
# as DQN, + Double, + Dueling, + prioritized replay, + 3-step returns, and all four, 5 seeds each (one
# job of 5 agents per variant):
#   python -m dqnrepro.train -m +experiment=ablation_cartpole      # 6 jobs, then:
#   python -m analysis.report --study <the study it printed>        # IQM with CIs, performance profile
# The variants are the options of conf/ablation/; any one runs alone as ablation=<name>.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 17.2 min (python -m dqnrepro.train -m +experiment=ablation_cartpole).
defaults:
  - cartpole_corrected
  - /ablation: dqn     # after the preset, so a variant's group overrides (replay=prioritized) win
  - _self_

experiment_name: ablation_cartpole
num_seeds: 5

hydra:
  sweeper:
    params:
      ablation: dqn,double,dueling,per,nstep3,all
