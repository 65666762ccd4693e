"""A tracking store or a disk that fails is named for what it is, with what to do, before any run or file
of the job exists; a disk that fills mid-run fails the runs with the reason, keeping what was saved.

Real SQLite stores; the read-only and full disks are a read-only bind mount and a small tmpfs in a
mount namespace of their own (``unshare -m``: CI runs as root, for whom a chmod proves nothing).
"""

from __future__ import annotations

import shutil
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from conftest import SMOKE, compose_config, subprocess_env
from dqnrepro.config import ConfigError
from dqnrepro.tracking import Tracker
from dqnrepro.train import run_training

JOB = ["+experiment=cartpole_corrected", *SMOKE, "logging.progress=false"]


@pytest.mark.parametrize(
    "content", [b"\x8f\x03 random bytes \x00\x17" * 200, b"my notes\n"], ids=["bytes", "text"]
)
def test_a_store_that_is_not_an_sqlite_database_is_refused_untouched(content, tmp_path):
    store = tmp_path / "mlflow.db"
    store.write_bytes(content)
    overrides = [*JOB, f"tracking_uri=sqlite:///{store}", f"output_dir={tmp_path / 'out'}"]
    with pytest.raises(
        ConfigError, match=r"is not an SQLite database, or is damaged .*point tracking_uri at"
    ):
        run_training(compose_config(overrides), overrides)
    assert store.read_bytes() == content and not (tmp_path / "out").exists()


def _hold_lock(db: Path, seconds: float) -> threading.Thread:
    """Another connection holding the database's write lock for ``seconds`` (as a parallel job or an open
    sqlite3 shell would)."""
    holder = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
    holder.execute("BEGIN EXCLUSIVE")
    release = threading.Timer(seconds, lambda: (holder.execute("COMMIT"), holder.close()))
    release.start()
    return release


def test_a_store_locked_at_start_is_waited_for_then_named(tmp_path):
    db = tmp_path / "mlflow.db"
    uri = f"sqlite:///{db}"
    made = subprocess.run(  # made by another process: this one opens it for the first time below
        [sys.executable, "-c", f"from dqnrepro.tracking import Tracker; Tracker({uri!r}, 'locked')"],
        env=subprocess_env(),
        capture_output=True,
        text=True,
    )
    assert made.returncode == 0, made.stderr[-2000:]
    release = _hold_lock(db, 9.0)
    with pytest.raises(ConfigError, match=r"is locked by another process .*fuser"):
        Tracker(uri, "locked", locked_wait_s=0)  # no patience: named after SQLite's own 5 s wait
    started = time.monotonic()
    tracker = Tracker(uri, "locked")  # the default patience outlasts the lock
    assert time.monotonic() - started >= 1  # it really waited for the lock
    release.join()
    tracker.start_runs([0], ["locked/seed0"], [{"seed": "0"}], {"a": "1"})
    assert MlflowClient(uri).get_run(tracker.runs[0]).info.status == "RUNNING"


def _namespace_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-m", "mount", "-t", "tmpfs", "tmpfs", "/mnt"], capture_output=True)
    return probe.returncode == 0


needs_mount_namespace = pytest.mark.skipif(
    not _namespace_works(), reason="needs `unshare -m` and the right to mount (root, as in CI)"
)


def _train_in_namespace(tmp_path: Path, mounts: str, *overrides: str) -> subprocess.CompletedProcess:
    """The CLI in a mount namespace of its own, after ``mounts`` (shell) ran in it."""
    command = [
        sys.executable,
        "-m",
        "dqnrepro.train",
        *JOB,
        f"hydra.run.dir={tmp_path / 'hydra'}",
        *overrides,
    ]
    script = f"{mounts} && exec {' '.join(map(_quote, command))}"
    return subprocess.run(
        ["unshare", "-m", "sh", "-c", script],
        cwd=tmp_path,
        env=subprocess_env(),
        capture_output=True,
        text=True,
    )


def _quote(arg: str) -> str:
    return "'" + arg.replace("'", "'\\''") + "'"


@needs_mount_namespace
def test_a_read_only_store_is_named_before_anything_is_written(tmp_path):
    stores = tmp_path / "stores"
    stores.mkdir()
    Tracker(f"sqlite:///{stores / 'mlflow.db'}", "cartpole")  # a good store, then mounted read-only
    before = (stores / "mlflow.db").read_bytes()
    done = _train_in_namespace(
        tmp_path,
        f"mount --bind -o ro {stores} {stores}",
        f"tracking_uri=sqlite:///{stores / 'mlflow.db'}",
        f"output_dir={tmp_path / 'out'}",
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert "is read-only" in done.stderr and "give a tracking_uri in a folder you can write" in done.stderr
    assert not (tmp_path / "out").exists() and (stores / "mlflow.db").read_bytes() == before


@needs_mount_namespace
def test_a_store_on_a_full_disk_is_named_before_anything_is_written(tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    done = _train_in_namespace(
        tmp_path,
        f"mount -t tmpfs -o size=256k tmpfs {full} && (head -c 1000000 /dev/zero >{full / 'fill'} || true)",
        f"tracking_uri=sqlite:///{full / 'mlflow.db'}",
        f"output_dir={tmp_path / 'out'}",
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert "has no space left" in done.stderr and "free space on its disk" in done.stderr
    assert not (tmp_path / "out").exists()


@needs_mount_namespace
def test_a_disk_that_fills_mid_run_fails_the_runs_with_the_reason_and_keeps_the_store(tmp_path):
    full = tmp_path / "full"
    full.mkdir()
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    done = _train_in_namespace(
        tmp_path,
        f"mount -t tmpfs -o size=96k tmpfs {full}",  # room for the config files, not for a checkpoint
        f"tracking_uri={uri}",
        f"output_dir={full / 'job'}",
        "checkpoint.every_env_steps=100",
    )
    assert done.returncode == 1, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    assert (
        "no space left to write" in done.stderr
        and "the previous checkpoint, if any, is intact" in done.stderr
    )
    client = MlflowClient(uri)
    [run] = client.search_runs([client.get_experiment_by_name("cartpole_corrected").experiment_id])
    assert run.info.status == "FAILED" and "no space left to write" in run.data.tags["status_reason"]
    assert client.get_metric_history(run.info.run_id, "episode/return")  # what was logged stays


def test_credentials_are_removed_from_any_text_that_quotes_a_url():
    from dqnrepro.uris import credentials_removed

    said = "API request to http://u:s3cret@127.0.0.1:5000/api/2.0 failed; see https://a@b.example/x"
    assert (
        credentials_removed(said)
        == "API request to http://127.0.0.1:5000/api/2.0 failed; see https://b.example/x"
    )
    assert (
        credentials_removed("sqlite:////tmp/m.db and user@example.org")
        == "sqlite:////tmp/m.db and user@example.org"
    )


def test_a_tag_filter_finds_a_value_with_either_quote_and_both(tmp_path):
    from mlflow.tracking import MlflowClient

    from dqnrepro.uris import tag_filter

    assert tag_filter("study", "plain") == "tags.study = 'plain'"
    assert tag_filter("study", "o'brien") == 'tags.study = "o\'brien"'
    assert tag_filter("study", 'it\'s "both"') == "tags.study LIKE 'it_s _both_'"
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.create_experiment("quotes")
    values = ["plain", "o'brien", 'say "hi"', 'it\'s "both"', "back\\slash"]
    for value in values:
        client.create_run(experiment, tags={"study": value})
    for value in values:
        found = [r.data.tags["study"] for r in client.search_runs([experiment], tag_filter("study", value))]
        assert value in found, value


def test_mlflows_locked_store_tracebacks_are_left_to_the_trackers_one_line(tmp_path, capsys):
    """MLflow logs each "database is locked" (or disk full) with its traceback (28 of them for one lock
    mid-run); the tracker says it once in its own words and drops those records, and no other."""
    import logging

    Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", "quiet")
    log = logging.getLogger("mlflow.store.db.utils")
    locked = log.makeRecord(
        log.name, logging.ERROR, __file__, 1, "SQLAlchemy database error.\n(x) database is locked", (), None
    )
    other = log.makeRecord(
        log.name, logging.ERROR, __file__, 1, "SQLAlchemy database error.\n(x) disk I/O error", (), None
    )
    full = log.makeRecord(
        log.name,
        logging.ERROR,
        __file__,
        1,
        "SQLAlchemy database error.\n(x) database or disk is full",
        (),
        None,
    )
    assert not log.filter(locked) and not log.filter(full) and log.filter(other)
    Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", "quiet")  # a second tracker adds no second filter
    assert sum(type(f).__name__ == "_NotAStoreProblem" for f in log.filters) == 1


@needs_mount_namespace
def test_a_store_whose_disk_fills_mid_run_is_named_as_full_waited_for_a_bounded_time_and_kept(tmp_path):
    """The store itself runs out of room while the job trains: said as a full store (not a server that
    does not answer), waited for ``logging.server_wait_s``, what it did not get saved to unsent.json."""
    full = tmp_path / "full"
    full.mkdir()
    store = full / "mlflow.db"
    code = f'from dqnrepro.tracking import Tracker; Tracker("sqlite:///{store}", "x")'
    make_store = f"{_quote(sys.executable)} -c {_quote(code)}"
    fill = f"head -c $(( $(df --output=avail -B1 {full} | tail -1) - 48000 )) /dev/zero > {full / 'fill'}"
    done = _train_in_namespace(
        tmp_path,
        f"mount -t tmpfs -o size=4m tmpfs {full} && {make_store} && ({fill} || true)",
        f"tracking_uri=sqlite:///{store}",
        f"output_dir={tmp_path / 'out'}",
        "budget.env_steps=6000",  # ~300 episodes: their metrics outgrow the 48 kB left
        "logging.server_wait_s=2",
        "logging.flush_every_s=0.2",
        "logging.mlflow_process=inline",
    )
    said = done.stderr
    assert done.returncode == 0, said[-2000:]
    assert "has no space left (free space on its disk" in said and "server unreachable" not in said, said[
        -2000:
    ]
    assert "did not come back within 2 s" in said and "stay as the store last had them (RUNNING)" in said
    assert (tmp_path / "out" / "unsent.json").is_file() and "Traceback" not in said
