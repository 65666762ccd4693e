# @package _global_
# The ablation study on MinAtar Breakout: the `minatar_dqn` preset as DQN, + Double, + Dueling,
# + prioritized replay, + 3-step returns, and all four, 5 seeds each (one job of 5 agents per variant):
#   python -m dqnrepro.train -m +experiment=ablation_minatar
# 1M frames per agent instead of the paper's 5M, to keep it to about a day on a 2-core CPU (30 agents
# at ~400 frames/s per core, measured here); budget.env_steps=5_000_000 for the paper's length.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 19.7 h (between 17.5 h and 22.9 h) (python -m dqnrepro.train -m +experiment=ablation_minatar).
defaults:
  - minatar_dqn
  - /ablation: dqn     # after the preset, so a variant's group overrides (replay=prioritized) win
  - _self_

experiment_name: ablation_minatar
num_seeds: 5

budget:
  env_steps: 1_000_000

hydra:
  sweeper:
    params:
      ablation: dqn,double,dueling,per,nstep3,all
