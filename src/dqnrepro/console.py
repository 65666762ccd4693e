"""What a job says: printed as before, and written to the job's log through the ``dqnrepro`` logger, which
Hydra's job logging (``conf/hydra/job_logging/dqnrepro.yaml``) sends to ``train.log`` in the job's
folder; outside Hydra (a test, ``run_training`` from Python) nothing is logged anywhere but the screen.

- ``say(message, error=False)``: printed (stderr for an error or warning) and logged;
- ``note(message)``: logged only (what the progress bar already shows on screen: a job's start, an agent's
  end).
"""

from __future__ import annotations

import logging
import sys

LOG = logging.getLogger("dqnrepro")
LOG.addHandler(logging.NullHandler())  # no handler of Hydra's: nothing, not logging's last-resort stderr


def say(message: str, error: bool = False) -> None:
    print(message, file=sys.stderr if error else sys.stdout, flush=True)
    (LOG.warning if error else LOG.info)(message)


def note(message: str) -> None:
    LOG.info(message)
