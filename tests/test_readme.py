"""The README is a front door that works: at most 150 lines, every link to a page that exists, and its
shell commands run as written, from a copy of the project folder, in the order the README gives them
(a command that cannot be quick here is skipped with the reason said)."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import ROOT, subprocess_env

README = ROOT / "README.md"

TRAIN = ".venv/bin/python -m dqnrepro.train"
# Commands that do not run here, each with why. Every other command of the README runs.
NOT_RUN = {
    "make train": "the cartpole preset until solved (under a minute, with its GIF); tests/test_learning.py "
    "trains the same preset on four seeds and checks the last line it prints",
    "make test": "the suite itself",
    f"{TRAIN} +experiment=cartpole_paper": "10 seeds x 1000 episodes (about 20 min)",
    f"{TRAIN} +experiment=cartpole_tuned num_seeds=10 device=cuda": "needs a GPU",
    f"{TRAIN} -m +experiment=cartpole_corrected +hparams_search=cartpole_optuna num_seeds=3": (
        "an Optuna search of many trials (tests/test_search.py runs a short one)"
    ),
    "make study": "the paper's 10-round study (about 30 min of both cores)",
    "make ui": "a server that runs until stopped (tests/test_tracking.py starts a real one)",
}


def readme_commands() -> list[str]:
    """The commands of the README's ``sh`` blocks, continuation lines joined, comments dropped."""
    blocks = re.findall(r"```sh\n(.*?)```", README.read_text(), flags=re.S)
    commands = []
    for block in blocks:
        for command in block.replace("\\\n", " ").splitlines():
            command = re.sub(r"\s+#.*$", "", command).strip()
            if command:
                commands.append(" ".join(command.split()))
    return commands


def test_the_readme_is_short_and_links_only_to_pages_that_exist():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    links = re.findall(r"\]\(([^)#]+)\)", text)
    assert links and all((ROOT / link).is_file() for link in links), links


@pytest.mark.slow
def test_every_readme_command_runs_as_written_or_says_why_not(tmp_path: Path):
    installed = ROOT / ".venv" / "bin" / ".installed"
    if not installed.is_file() or installed.stat().st_mtime < (ROOT / "pyproject.toml").stat().st_mtime:
        pytest.skip("the virtualenv is older than pyproject.toml: `make test` installs it first")
    commands = readme_commands()
    assert set(NOT_RUN) <= set(commands), set(NOT_RUN) - set(commands)  # no stale reasons
    runnable = [c for c in commands if c not in NOT_RUN]
    assert len(runnable) >= 4, runnable  # most of the front door is checked, not skipped
    project = tmp_path / "dqnrepro"  # a copy of the project folder, as a fresh clone has it
    untracked = set(
        subprocess.run(
            [
                "git",
                "-C",
                str(ROOT),
                "ls-files",
                "--others",
                "--ignored",
                "--exclude-standard",
                "--directory",
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
    )

    def not_in_a_clone(folder: str, names: list[str]) -> set[str]:
        """What a fresh clone lacks: the virtualenv, caches, local stores and run outputs."""
        here = Path(folder).resolve().relative_to(ROOT)
        return {n for n in names if f"{here / n}" in untracked or f"{here / n}/" in untracked}

    shutil.copytree(ROOT, project, copy_function=shutil.copy2, ignore=not_in_a_clone)
    (project / ".venv").symlink_to(ROOT / ".venv")  # mtimes kept: make sees the install as current
    env = subprocess_env(MLFLOW_TRACKING_URI=f"sqlite:///{tmp_path / 'mlflow.db'}", PYTHONPATH="")
    said: dict[str, str] = {}
    for command in runnable:
        done = subprocess.run(
            ["bash", "-c", command], cwd=project, env=env, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, f"{command}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
        said[command] = done.stdout
    evaluated = said[
        ".venv/bin/dqnrepro-evaluate last --episodes 10 --video"
    ]  # the newest job: the two agents
    assert evaluated.count("SOLVED (threshold 475)") == 2, evaluated
    videos = re.findall(r"; video (\S+\.gif)", evaluated)
    assert len(videos) == 2 and all((project / v).is_file() for v in videos), videos
    assert list((project / "reports").glob("*/report.html")), "make report wrote no report"


@pytest.mark.parametrize("command", sorted(NOT_RUN))
def test_a_command_not_run_here_is_still_a_valid_command_line(command: str):
    words = shlex.split(command)
    assert words[0] in ("make", ".venv/bin/python")
    if words[0] == "make":  # the target exists
        assert re.search(rf"^{words[1]}:", (ROOT / "Makefile").read_text(), flags=re.M)
