# @package _global_
# The Rainbow ablation (Hessel et al. 2018, Fig. 3) on Cartpole: the rainbow_cartpole preset and the preset
# minus each of its six ingredients, 5 seeds each (one job of 5 agents per variant):
#   python -m dqnrepro.train -m +experiment=ablation_rainbow_cartpole      # 7 jobs, then:
#   python -m analysis.report --study <the study it printed>          # IQM with CIs, profiles, P(X > Y)
# The variants are the options of conf/rainbow_ablation/; any one runs alone as rainbow_ablation=<name>.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-23): about 4.2 min (between 67 s and 7.3 min) (python -m dqnrepro.train -m +experiment=ablation_rainbow_cartpole).
defaults:
  - rainbow_cartpole
  - /rainbow_ablation: full   # after the preset, so a variant's group overrides (replay=uniform) win
  - _self_

experiment_name: ablation_rainbow_cartpole
num_seeds: 5

hydra:
  sweeper:
    params:
      rainbow_ablation: full,no_double,no_dueling,no_per,nstep1,no_distributional,no_noisy
