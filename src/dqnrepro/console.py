"""What a job says: printed as before, and written to the job's log through the ``dqnrepro`` logger, which
Hydra's job logging (``conf/hydra/job_logging/dqnrepro.yaml``) sends to ``train.log`` in the job's
folder; outside Hydra (a test, ``run_training`` from Python) nothing is logged anywhere but the screen.

- ``say(message, error=False)``: printed (stderr for an error or warning) and logged;
- ``note(message)``: logged only (what the progress bar already shows on screen: a job's start, an agent's
  end);
- ``JobLog``: the log's handler (Hydra's job logging names it), which holds what is logged in memory
  until ``open_job_log(folder)``: a job writes its train.log once it is accepted, a refused job none.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path
from typing import TextIO

LOG = logging.getLogger("dqnrepro")
LOG.addHandler(logging.NullHandler())  # no handler of Hydra's: nothing, not logging's last-resort stderr


def say(message: str, error: bool = False) -> None:
    print(message, file=sys.stderr if error else sys.stdout, flush=True)
    (LOG.warning if error else LOG.info)(message)


def note(message: str) -> None:
    LOG.info(message)


class JobLog(logging.Handler):
    """``train.log`` in the job's folder, opened once the job is accepted; until then the records wait
    here (the first ``HELD_MAX``: a job says a few lines before it starts)."""

    HELD_MAX = 10_000

    def __init__(self, level: int = logging.NOTSET) -> None:
        super().__init__(level)
        self.held: list[logging.LogRecord] = []
        self.stream: TextIO | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.stream is None:
            if len(self.held) < self.HELD_MAX:
                self.held.append(record)
            return
        try:
            self.stream.write(self.format(record) + "\n")
            self.stream.flush()
        except Exception:
            self.handleError(record)

    def open(self, path: Path) -> None:
        """Append to ``path`` (never through a link planted there), what waited first."""
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        with self.lock:  # type: ignore[union-attr]
            self.stream = os.fdopen(fd, "a", encoding="utf-8")
            held, self.held = self.held, []
        for record in held:
            self.emit(record)

    def close(self) -> None:
        if self.stream is not None:
            self.stream.close()
            self.stream = None
        self.held = []
        super().close()


def open_job_log(folder: Path) -> None:
    """The job is accepted: its log goes to ``<folder>/train.log`` from now on, what it said so far first."""
    for handler in logging.getLogger().handlers:
        if isinstance(handler, JobLog) and handler.stream is None:
            handler.open(folder / "train.log")
