"""dqnrepro: replicate and study DQN with pluggable components, seed populations and MLflow."""

import os

# Nothing dqnrepro runs sends traffic off the machine: MLflow's usage telemetry is off unless a user
# turns it on themselves (set before any part of dqnrepro imports MLflow; its processes inherit it).
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")

__version__ = "0.1.0"
# The revision of the numbers the code computes: raised by a change that, on purpose, makes existing
# presets train differently (a fixed bug, a new default). Runs are tagged with it, and the results
# ledger keys its cells by it, so rows trained before such a change never stand for the code after it.
NUMERICS_REVISION = 1
