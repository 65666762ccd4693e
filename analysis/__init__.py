"""dqnrepro's report: reads runs back through MLflow's API (no training code imported) and draws the study.

    python -m analysis.report [--store URI] [--study NAME] [--experiment NAME] [--out reports]

runs.py loads a study's runs and their per-episode scores, statistics.py holds the estimators
(rliable's definitions, scipy's bootstrap), figures.py draws, replication.py checks the seed paper's
claims, report.py writes ``reports/<study>/``.
"""
