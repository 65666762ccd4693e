"""dqnrepro: replicate and study DQN with pluggable components, seed populations and MLflow."""

__version__ = "0.1.0"
