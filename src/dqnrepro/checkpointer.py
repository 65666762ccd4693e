"""When the loop writes its population checkpoint, and what it keeps of a diverged agent.

``PopulationCheckpointer`` writes ``<output_dir>/checkpoint.pt`` (the job's identity plus the loop
state's ``state_dict()``) with ``checkpoint.json`` beside it, every ``checkpoint.every_env_steps``, on
a stop signal, and once more as finished; the file format itself is ``checkpoint.py``'s. It is handed
what it uses (the file's path, the tracker whose runs it names, the job's seeds, config and study), not
the whole job.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Any, Protocol

from dqnrepro import __version__
from dqnrepro.checkpoint import save_checkpoint, write_population_metadata
from dqnrepro.clocks import Clock
from dqnrepro.tracking import RunTracker


class LoopSnapshot(Protocol):
    """What a checkpoint is taken of: the loop's state (``state.LoopState``)."""

    env_step: int

    def state_dict(self) -> dict[str, Any]: ...


class PopulationCheckpointer:
    """The job's population checkpoint: when one is due, writing it, and keeping an agent's last good
    one when it diverges."""

    def __init__(
        self,
        path: Path,
        tracker: RunTracker,
        seeds: list[int],
        config: dict,
        study: str,
        every_env_steps: int | None,
    ) -> None:
        self.path, self.tracker, self.seeds = path, tracker, seeds
        self.config, self.study = config, study
        self.every = every_env_steps
        self.write_stats: dict[str, float] = {}  # the last checkpoint's size and write time

    def due(self, clock: Clock) -> bool:
        return self.every is not None and clock.loop_due(self.every)

    def save(self, state: LoopSnapshot) -> Path:
        """Everything needed to continue exactly, written atomically; metrics flushed first, so the
        store holds every point up to this step."""
        self.tracker.flush()
        payload = {
            "kind": "population",
            "dqnrepro_version": __version__,
            "config": self.config,
            "study": self.study,
            "run_ids": self.run_ids(),
            "finished": False,
            **state.state_dict(),
        }
        began = time.perf_counter()
        save_checkpoint(self.path, payload)
        self.write_stats = {
            "bytes": self.path.stat().st_size,
            "write_s": round(time.perf_counter() - began, 3),
        }
        self.write_metadata(False, state.env_step)
        return self.path

    def run_ids(self) -> list[str]:
        return [self.tracker.runs.get(s, "") for s in self.seeds]  # "": a queued seed, no run yet

    def write_metadata(self, finished: bool, env_step: int) -> None:
        write_population_metadata(
            self.path,
            {
                "config": self.config,
                "finished": finished,
                "env_step": env_step,
                "run_ids": self.run_ids(),
                **self.write_stats,
            },
        )

    def keep_last_good(self, agent_dir: Path) -> Path | None:
        """The newest population checkpoint, written while every agent's weights were still finite,
        kept as ``<agent_dir>/last_good_checkpoint.pt`` (None if none was written yet)."""
        if not self.path.is_file():
            return None
        last_good = agent_dir / "last_good_checkpoint.pt"
        last_good.unlink(missing_ok=True)
        try:
            os.link(self.path, last_good)  # the next checkpoint replaces the name, not this file
        except OSError:
            shutil.copyfile(self.path, last_good)
        return last_good
