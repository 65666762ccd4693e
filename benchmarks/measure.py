"""How the benchmark scripts measure, shared by all of them (imported by name: every script's own
folder, benchmarks/, is first on its import path):

    ROOT                          the checkout (its src/ is what a measurement runs)
    run_case(case, script, ...)   one measurement in a fresh Python process: ``script --case <case>``,
                                  its JSON result and peak RSS (default script: bench.py)
    peak_rss_mib()                the largest resident set of this process or a child it waited for
    cpu_name()                    the CPU's model name, for the tables' machine line

It imports nothing of dqnrepro: a script that times another checkout (revisions.py) must not bind this
one's package before the measured side puts its own src/ first.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks" / "bench.py"  # `make bench`'s cases, the default measured script


def peak_rss_mib() -> float:
    """The largest resident set of this process or any child it waited for (the tuned cases fork)."""
    usage = (resource.getrusage(who).ru_maxrss for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    return max(usage) / 1024


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def run_case(case: str, script: str | Path = BENCH, **kwargs) -> dict:
    """One measurement in a fresh Python process (``script --case <case> --<key> <value> ...``);
    returns the JSON result it prints last, with its peak RSS."""
    args = [sys.executable, str(script), "--case", case]
    for k, v in kwargs.items():
        args += [f"--{k}", str(v)]
    done = subprocess.run(
        args, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")}
    )
    if done.returncode != 0:
        raise RuntimeError(f"{case} {kwargs} failed:\n{done.stderr[-3000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    print(f"  {case} {kwargs}: {result['wall_s']:.1f} s", flush=True)
    return result
