"""Where and from what a run trained, as tags: the machine (timings from two machines are never compared
unlabelled) and the source's commit. The benchmarks label their rows with the same.

    machine_state()   tags cpu_model, cpu_cores (the cores this process may use)
    git_state()       tags git_commit, git_dirty (uncommitted changes to the code, not to results/ or docs/)
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def machine_state() -> dict[str, str]:
    """Where a run trained (tags cpu_model, cpu_cores: the cores this process may use): timings from two
    machines are never compared unlabelled."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 0
    return {"cpu_model": model, "cpu_cores": str(cores)}


def git_state() -> dict[str, str]:
    """The source's commit and whether it had uncommitted changes (tags git_commit, git_dirty)."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if head.returncode != 0:
            return {"git_commit": "unknown"}
        # the ledger and the pages made from it are data a study appends to while it runs, not code
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ":(top)"]
            + [":(top,exclude)results", ":(top,exclude)docs"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return {"git_commit": head.stdout.strip(), "git_dirty": str(bool(status.stdout.strip())).lower()}
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": "unknown"}
