"""The fast paths, fenced off from the algorithm: same numbers (or, for the hand-written backward, the
same gradient to ~1e-5), less per-call Python. Each is tested against the plain torch / MLflow path it
replaces, and one switch, ``fast_paths`` (default ``true``), turns them all off:

- ``backward.py``: the MLP's hand-written forward and backward pass and the gradient of DQN's TD loss by
  hand (plain path: autograd of ``learners.dqn.td_loss``; tests/test_fast_paths.py compares them);
- ``optimizers/``: torch's Adam, AdamW, RMSprop and RAdam on the learner's one flat tensor without
  ``torch.optim.Optimizer.step``'s per-call machinery, a package of one module per idea (plain path:
  ``torch.optim``'s own, bit for bit; tests/test_optimizers.py); their per-row step counts are what a
  refilling population needs, so ``population_size`` < ``num_seeds`` is refused with ``fast_paths=false``;
- ``tracker_process.py``: MLflow's client in a process of its own, started by the command line before
  ``train.py`` imports torch (plain path: the client in the job's process, ``logging.mlflow_process``).

The entry point reads the switch from the command line before Hydra composes (``off_in``), because the
MLflow process starts before that. What they save, measured: docs/performance.md.
"""

from __future__ import annotations

from collections.abc import Sequence

SWITCH = "fast_paths"


def off_in(argv: Sequence[str]) -> bool:
    """The command line turns the fast paths off (``fast_paths=false``, as Hydra would read it)."""
    return any(a.lstrip("+~").lower() in (f"{SWITCH}=false", f"{SWITCH}=0") for a in argv)
