"""Files a user gives are opened one way (``files.check_user_file``, ``read_user_text``, ``loads_json``):
only a regular file, its size checked before it is read, JSON nested no deeper than the parser allows.
A FIFO, /dev/zero, a folder or a JSON nested 100,000 deep gives one clear line at once, never a hang, a
read until memory runs out or a RecursionError traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import subprocess_env


def _fifo(tmp_path: Path) -> Path:
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


def _deep(tmp_path: Path) -> Path:
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    return path


@pytest.mark.parametrize("which", ["fifo", "dev-zero", "folder", "deep-json"])
def test_a_file_that_is_not_one_gives_one_line_at_once(tmp_path, which):
    given = {
        "fifo": lambda: _fifo(tmp_path),
        "dev-zero": lambda: Path("/dev/zero"),
        "folder": lambda: tmp_path,
        "deep-json": lambda: _deep(tmp_path),
    }[which]()
    commands = [
        [sys.executable, "-m", "dqnrepro.tracking", "import", str(given)],
        [str(Path(sys.executable).parent / "dqnrepro-evaluate"), str(given)],
        [sys.executable, "-m", "analysis.ledger", "show", "--ledger", str(tmp_path / "ledger")],
    ]
    if which != "deep-json":
        (tmp_path / "ledger").mkdir(exist_ok=True)
        if which == "fifo":
            os.mkfifo(tmp_path / "ledger" / "agents.csv")
        elif which == "folder":
            (tmp_path / "ledger" / "agents.csv").mkdir()
        else:
            (tmp_path / "ledger" / "agents.csv").symlink_to("/dev/zero")
    else:
        commands.pop()
    for command in commands:
        done = subprocess.run(command, env=subprocess_env(), capture_output=True, text=True, timeout=60)
        assert done.returncode != 0, (command, done.stdout[-500:])
        assert "Traceback" not in done.stderr, (command, done.stderr[-1500:])
        last = done.stderr.strip().splitlines()[-1]
        assert any(
            w in last
            for w in ("regular file", "nested too deeply", "not a dqnrepro", "FIFO", "device", "folder")
        ), (command, last)
