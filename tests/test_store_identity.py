"""One store identity: every store string, from any source, parsed once (``uris.parse_store``); an SQLite
store is its real file, checked as that file, and a query string or fragment that SQLite's driver would
read as options is refused. Another application's database is never written into, whichever way it is
spelt or reached (training, evaluate, the report and ledger, the Optuna sweeper's storage)."""

from __future__ import annotations

import hashlib
import os
import re
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from conftest import ROOT, compose_config, subprocess_env
from dqnrepro.config.before_hydra import check_stores
from dqnrepro.config_files import CONF_DIR
from dqnrepro.errors import ConfigError
from dqnrepro.uris import parse_store


def _foreign(path: Path) -> str:
    """Another application's SQLite database; returns its checksum."""
    with sqlite3.connect(path) as con:
        con.execute("CREATE TABLE accounts (id INTEGER, owner TEXT)")
        con.execute("INSERT INTO accounts VALUES (1, 'alice')")
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_every_spelling_of_one_sqlite_store_is_one_identity(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    spellings = [
        f"sqlite:///{tmp_path}/real/mlflow.db",
        f"sqlite:////{tmp_path}//real//mlflow.db",
        f"sqlite:///{tmp_path}/link/../real/./mlflow.db",
        f"sqlite:///{tmp_path}/link/mlflow.db",
        "sqlite:///real/mlflow.db",  # relative to the folder the command runs in
    ]
    stores = {parse_store(s, cwd=tmp_path) for s in spellings}
    assert {s.identity for s in stores} == {f"sqlite://{tmp_path.resolve()}/real/mlflow.db"}
    assert {s.uri for s in stores} == {f"sqlite:///{tmp_path.resolve()}/real/mlflow.db"}
    assert {s.sqlite_file for s in stores} == {tmp_path.resolve() / "real" / "mlflow.db"}
    servers = [
        "http://alice:pw@LOCALHOST:80//api/",
        "http://localhost/api",
        "http://localhost:80/api/",
    ]
    parsed = [parse_store(s) for s in servers]
    assert {s.identity for s in parsed} == {"http://localhost:80/api"}
    assert all("pw" not in s.shown and "pw" not in s.identity for s in parsed)
    assert parsed[0].uri == "http://alice:pw@localhost:80/api"  # MLflow's client alone gets them


@pytest.mark.parametrize(
    "tail, why",
    [
        ("foreign.db?timeout=5", "query string or fragment"),
        ("foreign.db?mode=rwc", "query string or fragment"),
        ("app#data.db", "query string or fragment"),
        ("", "is a folder"),
    ],
)
def test_a_store_string_sqlite_would_read_differently_is_refused(tmp_path, tail, why):
    with pytest.raises(ConfigError, match=why):
        parse_store(f"sqlite:///{tmp_path}/{tail}")
    for bad in ("sqlite://", "sqlite:///", "http://:5000", "http://h/?x=1", "http://h:99999"):
        with pytest.raises(ConfigError):
            parse_store(bad)


def _train(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole", "smoke=true", *args],
        cwd=cwd,
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize(
    ("store", "end_to_end"),
    [
        ("sqlite:///{d}/foreign.db?timeout=5", True),  # a query string: the command, as a user runs it
        ("sqlite:///{d}/foreign.db?mode=rwc", False),
        ("sqlite:///{d}/app#data.db", False),  # the check once opened (and created) a stray file "app"
        ("sqlite:///{d}/link.db", True),  # a link to the foreign database: its real file is checked
        ("sqlite:///{d}//./foreign.db", False),
    ],
)
def test_training_never_writes_into_another_applications_database(tmp_path, store, end_to_end, monkeypatch):
    """Each spelling refused both ways (on the command line, in ``MLFLOW_TRACKING_URI``); one of each kind
    of refusal through the command, the others through its check before Hydra writes anything
    (``check_stores``, what the command calls) on the config Hydra composes, in this process."""
    work = tmp_path / "work"
    work.mkdir()
    before = _foreign(tmp_path / "foreign.db")
    (tmp_path / "link.db").symlink_to(tmp_path / "foreign.db")
    refused = "query string|something else"
    for how in ([f"tracking_uri='{store.format(d=tmp_path)}'"], []):  # quoted as Hydra's grammar wants
        env_store = {} if how else {"MLFLOW_TRACKING_URI": store.format(d=tmp_path)}
        if not end_to_end:
            with monkeypatch.context() as env:
                env.chdir(work)
                for key, value in env_store.items():
                    env.setenv(key, value)
                with pytest.raises(ConfigError, match=refused):
                    check_stores(compose_config(["+experiment=cartpole", "smoke=true", *how]))
            continue
        done = subprocess.run(
            [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole", "smoke=true", *how],
            cwd=work,
            env=subprocess_env(**env_store),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 2, done.stderr[-2000:]
        assert "configuration error" in done.stderr and re.search(refused, done.stderr)
    assert hashlib.sha256((tmp_path / "foreign.db").read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.db", "link.db", "work"]  # no stray "app"
    assert list(work.iterdir()) == []  # nothing written


def test_the_optuna_storage_is_checked_as_its_real_file(tmp_path):
    before = _foreign(tmp_path / "foreign.db")
    with sqlite3.connect(tmp_path / "mlflow.db") as con:  # an MLflow store is not Optuna's storage either
        con.execute("CREATE TABLE experiments (id INTEGER)")
        con.execute("CREATE TABLE runs (id INTEGER)")
    mlflow_before = hashlib.sha256((tmp_path / "mlflow.db").read_bytes()).hexdigest()
    # an MLflow store named as the storage: through the check the command makes before Hydra writes
    # (check_stores), on the config Hydra composes with its own section, in this process
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF_DIR)):
        composed = compose(
            "train",
            overrides=[
                "+experiment=cartpole",
                "smoke=true",
                "+hparams_search=cartpole_optuna",
                f"hydra.sweeper.storage=sqlite:///{tmp_path}/mlflow.db",
                f"tracking_uri=sqlite:///{tmp_path}/store/mlflow.db",
            ],
            return_hydra_config=True,
        )
    with pytest.raises(ConfigError, match=r"hydra\.sweeper\.storage .* not an Optuna store"):
        check_stores(composed)
    for storage in (  # a foreign database, and a spelling Hydra's grammar refuses: the command itself
        f"sqlite:///{tmp_path}/foreign.db",
        "sqlite:///x.db?timeout=1",
    ):
        done = _train(
            tmp_path,
            "-m",
            "+hparams_search=cartpole_optuna",
            f"hydra.sweeper.storage={storage}",
            "hydra.sweeper.n_trials=1",
            f"tracking_uri=sqlite:///{tmp_path}/store/mlflow.db",
        )
        assert done.returncode == 2, done.stderr[-2000:]
        assert "hydra.sweeper.storage" in done.stderr, done.stderr[-2000:]
    assert hashlib.sha256((tmp_path / "foreign.db").read_bytes()).hexdigest() == before
    assert hashlib.sha256((tmp_path / "mlflow.db").read_bytes()).hexdigest() == mlflow_before
    assert not (tmp_path / "store").exists() and not (tmp_path / "x.db").exists()


def test_evaluate_and_the_report_refuse_the_same_spellings(tmp_path):
    before = _foreign(tmp_path / "foreign.db")
    bin_dir = Path(sys.executable).parent
    for command in (
        [
            str(bin_dir / "dqnrepro-evaluate"),
            "no-such-run-id",
            "--store",
            f"sqlite:///{tmp_path}/foreign.db?timeout=5",
        ],
        [sys.executable, "-m", "analysis.report", "--store", f"sqlite:///{tmp_path}/foreign.db?timeout=5"],
        [sys.executable, "-m", "analysis.report", "--store", f"sqlite:///{tmp_path}/foreign.db"],
        [
            sys.executable,
            "-m",
            "analysis.ledger",
            "export",
            "--study",
            "s",
            "--store",
            f"sqlite:///{tmp_path}/app#x.db",
        ],
    ):
        done = subprocess.run(
            command, cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=120
        )
        assert done.returncode != 0 and "Traceback" not in done.stderr, (command, done.stderr[-2000:])
    assert hashlib.sha256((tmp_path / "foreign.db").read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["foreign.db"], os.listdir(tmp_path)


def test_make_targets_pass_user_values_as_arguments_never_as_code(tmp_path):
    before = _foreign(tmp_path / "foreign.db")
    planted = tmp_path / "PWNED"
    attacks = [
        (
            "study",
            f"STORE=sqlite:///{tmp_path}/foreign.db?x=');import os;os.system('touch {planted}');('",
            "STUDY=s",
        ),
        ("study", f'STORE=ftp://x"; touch {planted}; echo "', "STUDY=s"),  # refused, and never run by a shell
        ("ui", f"STORE=sqlite:///{tmp_path}/foreign.db", f"PORT=1; touch {planted}"),
        ("ui", "STORE=http://127.0.0.1:9", "PORT=5000"),
        ("server", f"STORE=sqlite:///{tmp_path}/foreign.db", "PORT=5000"),
    ]
    for target, *values in attacks:
        done = subprocess.run(
            ["make", "-s", "-C", str(ROOT), target, *values, f"REPORTS={tmp_path}/reports"],
            env=subprocess_env(),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode != 0 and "dqnrepro" in done.stderr, (target, done.stderr[-1500:])
        assert not planted.exists(), (target, values)
    assert hashlib.sha256((tmp_path / "foreign.db").read_bytes()).hexdigest() == before


def test_one_job_per_run_whatever_the_folder_the_store_spelling_or_tmpdir(tmp_path):
    import shutil
    import signal

    from test_refill import _finish, _train, _wait_for_glob

    db = tmp_path / "store" / "mlflow.db"
    args = [
        "+experiment=cartpole_corrected",
        "budget.env_steps=30000",
        "budget.stop_when_solved=false",
        "checkpoint.every_env_steps=300",
        "eval.episodes=1",
        "logging.progress=false",
    ]
    first = _train([*args, f"tracking_uri=sqlite:///{db}", f"output_dir={tmp_path / 'cut'}"], tmp_path)
    _wait_for_glob(tmp_path / "cut", "checkpoint.pt", first)
    first.send_signal(signal.SIGTERM)
    _finish(first, expect=128 + signal.SIGTERM)
    shutil.copytree(tmp_path / "cut", tmp_path / "copy")
    running = _train(
        [*args, f"tracking_uri=sqlite:///{db}", f"resume={tmp_path / 'cut' / 'checkpoint.pt'}"], tmp_path
    )
    try:
        time.sleep(1)
        deadline = time.time() + 120
        while not _mentions(tmp_path, "resumed"):  # it holds its folder and its runs
            assert running.poll() is None and time.time() < deadline, running.communicate()[0][-2000:]
            time.sleep(0.2)
        spelled = f"sqlite:////{db.parent}//./{db.name}"  # the same store, spelled otherwise
        copy = subprocess.run(
            [
                sys.executable,
                "-m",
                "dqnrepro.train",
                *args,
                f"tracking_uri={spelled}",
                f"resume={tmp_path / 'copy' / 'checkpoint.pt'}",
            ],
            cwd=tmp_path,
            env=subprocess_env(),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert copy.returncode == 2 and "is being trained by another job now" in copy.stderr, copy.stderr[
            -1500:
        ]
        other_tmp = tmp_path / "tmp2"
        other_tmp.mkdir()
        again = subprocess.run(
            [
                sys.executable,
                "-m",
                "dqnrepro.train",
                *args,
                f"tracking_uri=sqlite:///{db}",
                f"resume={tmp_path / 'cut' / 'checkpoint.pt'}",
            ],
            cwd=tmp_path,
            env=subprocess_env(TMPDIR=str(other_tmp)),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert again.returncode == 2 and "in use" in again.stderr, again.stderr[-1500:]
        assert running.poll() is None  # the job that holds the run trains on
    finally:
        running.send_signal(signal.SIGTERM)
        running.communicate(timeout=300)


def _mentions(root: Path, text: str) -> bool:
    return any(text in log.read_text(errors="replace") for log in root.rglob("train.log"))
