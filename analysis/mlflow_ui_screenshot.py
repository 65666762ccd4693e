"""Screenshot of a sweep's run comparison in the MLflow UI, taken with headless Chromium.

    python analysis/mlflow_ui_screenshot.py --store sqlite:///$PWD/mlflow.db --out docs/mlflow_sweep.png

Starts `mlflow ui` on a free 127.0.0.1 port over the store, finds the newest sweep (its parent run)
or the one named by --study, opens MLflow's compare-runs page for the sweep's runs in headless
Chromium (Debian's `chromium` package) and saves the picture. Without Chromium it says so and exits 0.
Reads MLflow only through its client API.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

from mlflow.tracking import MlflowClient

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sweep_runs(client: MlflowClient, study: str | None) -> tuple[str, list[str]]:
    """(experiment id, run ids) of the sweep: the newest parent run's children, or those of --study."""
    filter_string = "tags.sweep = 'parent'" + (f" and tags.study = '{study}'" if study else "")
    experiments = [e.experiment_id for e in client.search_experiments()]
    parents = client.search_runs(
        experiments, filter_string, order_by=["attributes.start_time DESC"], max_results=1
    )
    if not parents:
        raise SystemExit(f"no sweep found in the store{f' for study {study!r}' if study else ''}")
    parent = parents[0]
    children = client.search_runs(
        [parent.info.experiment_id], f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'", max_results=100
    )
    return parent.info.experiment_id, [r.info.run_id for r in children]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=f"sqlite:///{Path.cwd() / 'mlflow.db'}")
    parser.add_argument("--study", default=None)
    parser.add_argument("--out", type=Path, default=Path("docs/mlflow_sweep.png"))
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("chromium is not installed (Debian: apt-get install chromium); no screenshot taken")
        return 0
    experiment_id, run_ids = sweep_runs(MlflowClient(args.store), args.study)
    port = _free_port()
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mlflow",
            "ui",
            "--backend-store-uri",
            args.store,
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--workers",
            "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                time.sleep(0.5)
        query = urllib.parse.urlencode(
            {"runs": json.dumps(run_ids), "experiments": json.dumps([experiment_id])}
        )
        url = f"http://127.0.0.1:{port}/#/compare-runs?{query}"
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as profile:
            subprocess.run(
                [
                    chromium,
                    *CHROMIUM_FLAGS,
                    f"--user-data-dir={profile}",
                    "--window-size=1600,1200",
                    "--virtual-time-budget=20000",
                    f"--screenshot={args.out.resolve()}",
                    url,
                ],
                check=True,
                capture_output=True,
                timeout=180,
            )
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(f"{len(run_ids)} runs of the sweep compared: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
