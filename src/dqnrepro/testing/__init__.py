"""Test-only parts of dqnrepro: nothing here runs in a job unless a ``debug.*`` key asks for it.

- ``faults``: ``FaultInjection``, the observer that makes one agent's weights NaN at an env step
  (``debug.nan_weights_at_env_step``, ``debug.nan_agent``): what a diverging agent looks like.
"""
