"""A Hydra sweeper for Optuna >= 3 (Hydra's own optuna plugin requires optuna < 3)."""
