"""``make study``'s queue (src/dqnrepro/study.py): jobs taken in order by the first free lane, lanes busy
at once, a failing job failing the study but not the others, a stop reaching every running job; and the
paper's study trains each preset on seeds 0-9 exactly once. Stand-in jobs are real processes."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import pytest

from dqnrepro import study
from dqnrepro.errors import ConfigError


def sleeper(seconds: float, code: int = 0) -> list[str]:
    return [sys.executable, "-c", f"import sys, time; print('hi'); time.sleep({seconds}); sys.exit({code})"]


def test_the_first_free_lane_takes_the_next_job_in_order(tmp_path: Path):
    queue = study.Queue(2, tmp_path)
    jobs = [
        ("long", sleeper(1.5)),
        ("short1", sleeper(0.3)),
        ("short2", sleeper(0.3)),
        ("short3", sleeper(0.3)),
    ]
    outcomes = queue.run(jobs)
    by_name = {o.name: o for o in outcomes}
    assert [o.name for o in outcomes] == ["long", "short1", "short2", "short3"]
    assert all(o.returncode == 0 for o in outcomes)
    # both lanes busy from the start; the short jobs follow each other on the lane "long" does not hold
    assert by_name["long"].started_s < 0.5 and by_name["short1"].started_s < 0.5
    assert by_name["short1"].started_s < by_name["short2"].started_s < by_name["short3"].started_s
    assert by_name["short3"].started_s < by_name["long"].started_s + by_name["long"].wall_s
    total = max(o.started_s + o.wall_s for o in outcomes)
    assert total < sum(o.wall_s for o in outcomes) - 0.5  # the lanes ran at once
    assert (tmp_path / "short2.log").read_text().strip() == "hi"


def test_a_failing_job_fails_only_itself(tmp_path: Path):
    outcomes = study.Queue(2, tmp_path).run(
        [("bad", sleeper(0.1, 3)), ("good", sleeper(0.2)), ("after", sleeper(0.1))]
    )
    assert [(o.name, o.returncode) for o in outcomes] == [("bad", 3), ("good", 0), ("after", 0)]


def test_a_stop_reaches_every_running_job_and_starts_no_waiting_one(tmp_path: Path):
    queue = study.Queue(2, tmp_path)
    results: list = []
    runner = threading.Thread(
        target=lambda: results.extend(queue.run([(f"j{i}", sleeper(60)) for i in range(4)]))
    )
    runner.start()
    deadline = time.time() + 30
    while len(queue.running) < 2 and time.time() < deadline:
        time.sleep(0.05)
    began = time.time()
    queue.stop()
    runner.join(timeout=30)
    assert not runner.is_alive() and time.time() - began < 20
    assert [o.returncode for o in results[:2]] == [-15, -15]  # SIGTERM
    assert [o.wall_s for o in results[2:]] == [0.0, 0.0]  # never started
    assert not (tmp_path / "j2.log").exists()


def test_the_paper_study_trains_each_preset_on_seeds_0_to_9_once(tmp_path: Path):
    seeds: dict[str, list[int]] = {}
    for job in study.PAPER10:
        command = job.command("paper10", tmp_path)
        count = int(next(o for o in command if o.startswith("num_seeds=")).split("=")[1])
        seeds.setdefault(job.experiment, []).extend(range(job.first_seed, job.first_seed + count))
        assert "study=paper10" in command and f"hydra.run.dir={tmp_path / job.name}" in command
    assert seeds == {
        name: list(range(10)) for name in ("cartpole_paper", "cartpole_tuned", "cartpole_corrected")
    }
    assert study.PAPER10[0].experiment == "cartpole_paper"  # the longest work first


def test_bad_arguments_are_refused_before_any_job_starts(tmp_path: Path, capsys: pytest.CaptureFixture):
    assert study.main(["--study", "../elsewhere", "--logs", str(tmp_path / "logs")]) == 2
    assert "study" in capsys.readouterr().err
    assert study.main(["--lanes", "0", "--logs", str(tmp_path / "logs")]) == 2
    assert not (tmp_path / "logs").exists()
    with pytest.raises(ConfigError, match="lanes"):
        study.Queue(0, tmp_path)
