# @package _global_
# The Rainbow ablation (Hessel et al. 2018, Fig. 3) on Minatar: the rainbow_minatar preset and the preset
# minus each of its six ingredients, 5 seeds each (one job of 5 agents per variant):
#   python -m dqnrepro.train -m +experiment=ablation_rainbow_minatar      # 7 jobs, then:
#   python -m analysis.report --study <the study it printed>          # IQM with CIs, profiles, P(X > Y)
# The variants are the options of conf/rainbow_ablation/; any one runs alone as rainbow_ablation=<name>.
# Estimate (plan=true, AMD EPYC, 2 cores, 2026-12-22): about 100.6 h (between 98.3 h and 102.9 h) (python -m dqnrepro.train -m +experiment=ablation_rainbow_minatar).
# That is Revisiting Rainbow's budget (10M frames per agent) on a 2-core machine: ~29 h per job of 5
# agents on one core. On a Slurm cluster, all 7 jobs at once through the Submitit launcher (a job
# pre-empted or past its time limit is requeued and resumes from its checkpoint with resume=auto):
#   python -m dqnrepro.train -m +experiment=ablation_rainbow_minatar hydra/launcher=submitit_slurm \
#       hydra.launcher.partition=<partition> hydra.launcher.cpus_per_task=2 hydra.launcher.mem_gb=4 \
#       hydra.launcher.timeout_min=1800 resume=auto tracking_uri=<a shared MLflow server>
defaults:
  - rainbow_minatar
  - /rainbow_ablation: full   # after the preset, so a variant's group overrides (replay=uniform) win
  - _self_

experiment_name: ablation_rainbow_minatar
num_seeds: 5

hydra:
  sweeper:
    params:
      rainbow_ablation: full,no_double,no_dueling,no_per,nstep1,no_distributional,no_noisy_minatar
