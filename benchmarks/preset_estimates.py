"""Each preset's header quotes what ``plan=true`` estimates for it on this machine, as one line:

    # Estimate (plan=true, <CPU>, <cores> cores, <date>): about 10.7 min (python -m dqnrepro.train ...).

    python benchmarks/preset_estimates.py                 # every preset in conf/experiment/
    python benchmarks/preset_estimates.py cartpole lunarlander

A preset whose config runs as a multirun (the ablations: a ``hydra.sweeper.params`` of their own) is
planned as one (``-m``); the line replaces the one an earlier run wrote. Nothing is trained or written
but the headers (``plan=true`` writes nothing).
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # this checkout's presets and code, as its plan=true runs them
from dqnrepro.config_files import CONF_DIR  # noqa: E402

PRESETS = CONF_DIR / "experiment"
MARK = "# Estimate (plan=true"


def planned(name: str) -> tuple[str, str]:
    """(the launch's estimate, the command) for the preset, from ``plan=true``'s output."""
    text = (PRESETS / f"{name}.yaml").read_text()
    multirun = "sweeper:" in text and "params:" in text
    cmd = ["-m"] if multirun else []
    cmd += [f"+experiment={name}"]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", *cmd, "plan=true"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    found = re.search(r"the launch: (.+) of wall time", done.stdout)
    if done.returncode != 0 or not found:
        raise RuntimeError(f"{name}: plan=true failed: {(done.stderr or done.stdout)[-500:]}")
    return found.group(1), "python -m dqnrepro.train " + " ".join(cmd)


def machine() -> str:
    from dqnrepro.tracking.provenance import machine_state

    m = machine_state()
    return f"{m['cpu_model']}, {m['cpu_cores']} cores"


def write_line(name: str, line: str) -> None:
    """The estimate as the header's last comment line (replacing an earlier one)."""
    path = PRESETS / f"{name}.yaml"
    lines = [x for x in path.read_text().splitlines() if not x.startswith(MARK)]
    at = next(i for i, x in enumerate(lines) if not x.startswith("#"))
    path.write_text("\n".join([*lines[:at], line, *lines[at:]]) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("presets", nargs="*", help="preset names (default: every one)")
    args = parser.parse_args()
    names = args.presets or sorted(p.stem for p in PRESETS.glob("*.yaml"))
    where, today = machine(), datetime.date.today().isoformat()
    for name in names:
        try:
            estimate, command = planned(name)
        except RuntimeError as err:
            print(err, file=sys.stderr)
            continue
        line = f"{MARK}, {where}, {today}): {estimate} ({command})."
        write_line(name, line)
        print(f"{name}: {estimate}", flush=True)


if __name__ == "__main__":
    main()
