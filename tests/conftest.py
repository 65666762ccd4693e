"""Shared helpers: compose configs from conf/, train for real into a real MLflow store in a temp dir."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time

# Nothing a test runs may phone home (set before mlflow is imported anywhere).
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
os.environ.setdefault("DO_NOT_TRACK", "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402
from mlflow.tracking import MlflowClient  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from dqnrepro.config import COMPONENT_GROUPS  # noqa: E402
from dqnrepro.config_files import CONF_DIR  # noqa: E402
from dqnrepro.plugins import conf_dirs  # noqa: E402
from dqnrepro.train import TrainResult, run_training  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONF = CONF_DIR  # the package's config folder (the checkout's conf/ links to it)
GROUPS = COMPONENT_GROUPS  # every component family under conf/
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))


def options(group: str) -> list[str]:
    """Every option of ``group``: the project's and the installed plugins' (``dqnrepro.plugins``)."""
    folders = [CONF, *(plugin.path for plugin in conf_dirs())]
    return sorted(p.stem for folder in folders for p in (folder / group).glob("*.yaml"))


def compose_config(overrides: list[str]) -> DictConfig:
    with initialize_config_dir(version_base="1.3", config_dir=str(CONF)):
        return compose("train", overrides=overrides)


# `make test-fast` (-m fast): the inner-loop subset, within 2 minutes on two cores. The files of pure
# functions and components on hand-worked numbers, the house's shape, and the short trainings that cover
# the loop; a test marked slow never joins it. Every test still runs in `make test`.
FAST_FILES = {
    "test_agent.py",
    "test_architecture.py",
    "test_clocks.py",
    "test_code_shape.py",
    "test_fast_paths.py",
    "test_frame_replay.py",
    "test_losses.py",
    "test_precision.py",
    "test_prioritized.py",
    "test_readme.py",
    "test_replay.py",
    "test_schedules.py",
    "test_study.py",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in FAST_FILES and item.get_closest_marker("slow") is None:
            item.add_marker(pytest.mark.fast)


def pytest_terminal_summary(terminalreporter) -> None:
    """The behaviour guard says which reference each characterisation config met (a recorded entry, or
    the reference computed on this machine) and what that cost (tests/test_characterisation.py)."""
    lines = [
        value
        for outcome in ("passed", "failed")
        for report in terminalreporter.stats.get(outcome, [])
        for key, value in getattr(report, "user_properties", [])
        if key == "characterisation"
    ]
    if lines:
        terminalreporter.section("characterisation")
        for line in sorted(lines):
            terminalreporter.write_line(line)


@pytest.fixture(autouse=True)
def _no_external_tracking_uri(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)


@pytest.fixture(scope="session")
def store_uri(tmp_path_factory: pytest.TempPathFactory) -> str:
    """One real SQLite store for the session (creating one costs seconds); tests tell runs apart by study."""
    return f"sqlite:///{tmp_path_factory.mktemp('store') / 'mlflow.db'}"


@pytest.fixture
def train(store_uri: str, tmp_path: Path, request: pytest.FixtureRequest):
    """train(overrides) -> TrainResult: a real short training into the session store."""

    jobs = iter(range(1_000_000))

    def _train(overrides: list[str], study: str | None = None) -> TrainResult:
        study = study or re.sub(r"[^A-Za-z0-9_-]+", "-", request.node.name).strip("-")
        full = [
            *overrides,
            f"tracking_uri={store_uri}",
            f"output_dir={tmp_path / study / f'job{next(jobs)}'}",  # a new, empty folder per job
            f"study={study}",
            "logging.progress=false",
        ]
        cfg = compose_config(full)
        return run_training(cfg, overrides)

    return _train


@pytest.fixture
def client(store_uri: str) -> MlflowClient:
    return MlflowClient(tracking_uri=store_uri)


# A few hundred env steps with learning switched on early: enough to exercise every code path.
# the distributional learners with small settings for CartPole (IQN's paper counts cost ~20x more here)
SMALL_DISTRIBUTIONAL = {
    "c51": ["learner=c51_cartpole"],
    "qr": ["learner=qr", "learner.num_quantiles=32"],
    "iqn": [
        "learner=iqn",
        "learner.num_tau_samples=8",
        "learner.num_tau_prime_samples=8",
        "learner.num_quantile_samples=8",
    ],
}

SMOKE = [
    "budget.env_steps=300",
    "budget.episodes=null",
    "agent.learning_starts=64",
    "agent.batch_size=32",
    "agent.train_every=1",
    "agent.gradient_steps=1",
    "eval.episodes=1",
    "logging.train_every_env_steps=50",
]


def subprocess_env(**extra: str) -> dict[str, str]:
    """The environment for a child process: telemetry off, this checkout's sources first."""
    return {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "PYTHONPATH": str(ROOT / "src"), **extra}


def train_cli(args: list[str], cwd: Path, timeout: int = 300, **env: str) -> subprocess.CompletedProcess:
    """``python -m dqnrepro.train ARGS`` in ``cwd``, as a user runs it: its exit status and its output."""
    return subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=subprocess_env(**env),
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MlflowServer:
    """A real ``mlflow server`` on 127.0.0.1, which a test may stop and start again on the same port."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.port = folder, _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def start(self) -> MlflowServer:
        log = open(self.folder / "server.log", "a")  # noqa: SIM115 (a file, not a pipe: a full pipe blocks it)
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "mlflow",
                "server",
                "--host",
                "127.0.0.1",
                "--port",
                str(self.port),
                "--backend-store-uri",
                f"sqlite:///{self.folder / 'server.db'}",
                "--artifacts-destination",
                str(self.folder / "server-artifacts"),
                "--workers",
                "1",
            ],
            stdout=subprocess.DEVNULL,
            stderr=log,
            env=subprocess_env(MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false"),  # 2 processes, ~0.5 GiB
            start_new_session=True,  # stop() ends its worker processes too
        )
        log.close()
        deadline = time.time() + 90
        while time.time() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=1):
                    return self
            except OSError:
                if self.proc.poll() is not None:
                    raise RuntimeError((self.folder / "server.log").read_text()[-2000:]) from None
                time.sleep(0.5)
        self.stop()
        raise RuntimeError("mlflow server did not start")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self.proc is not None:  # its workers can outlive it: none may be left holding the port
            deadline = time.time() + 10
            while _group_alive(self.proc.pid) and time.time() < deadline + 5:
                if time.time() > deadline:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                time.sleep(0.1)
        self.proc = None


def _group_alive(group: int) -> bool:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture(scope="session")
def shared_mlflow_server(tmp_path_factory: pytest.TempPathFactory):
    """One server for the session (starting one costs seconds), its files in ``.folder``: for tests that
    tell their runs apart by id or study and never stop it."""
    server = MlflowServer(tmp_path_factory.mktemp("server")).start()
    yield server
    server.stop()


@pytest.fixture
def mlflow_server(shared_mlflow_server: MlflowServer) -> str:
    return shared_mlflow_server.url
