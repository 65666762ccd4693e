"""Screenshot of a sweep's runs table in the MLflow UI: the parent run expanded over its child runs (named
by what sets each job apart), with the parent's summary metrics and the swept params as columns.

    python analysis/mlflow_ui_screenshot.py --store sqlite:///$PWD/mlflow.db --out docs/mlflow_sweep_DATE.png

Starts `mlflow ui` on a free 127.0.0.1 port over the store, finds the newest sweep (its parent run) or
the one named by --study, opens the experiment's runs view in Debian's `chromium` driven by Playwright
(the `screenshot` extra; no browser is downloaded), closes the assistant panel, expands the parent,
picks the columns and saves the picture. Without Chromium or Playwright it says so and exits 0.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from mlflow.tracking import MlflowClient

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--disable-background-networking"]
PARENT_METRICS = ("best_iqm_final_eval", "solved_fraction")  # then v<i>/iqm_final_eval per variant


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sweep_parent(client: MlflowClient, study: str | None) -> Any:
    """The newest sweep's parent run, or that of --study."""
    filter_string = "tags.sweep = 'parent'" + (f" and tags.study = '{study}'" if study else "")
    experiments = [e.experiment_id for e in client.search_experiments()]
    parents = client.search_runs(
        experiments, filter_string, order_by=["attributes.start_time DESC"], max_results=1
    )
    if not parents:
        raise SystemExit(f"no sweep found in the store{f' for study {study!r}' if study else ''}")
    return parents[0]


def columns_of(parent: Any) -> list[str]:
    """The columns shown: the parent's summary metrics, each variant's IQM, and the swept params."""
    variants = sorted(k for k in parent.data.metrics if k.endswith("/iqm_final_eval"))
    swept = sorted(k for k, v in parent.data.params.items() if "," in v)
    return [*PARENT_METRICS, *variants, "eval/return_mean", *swept]


def _serve(store: str, port: int) -> subprocess.Popen:
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false"}
    command = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", store]
    command += ["--host", "127.0.0.1", "--port", str(port), "--workers", "1"]
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=1):
                return server
        except OSError:
            time.sleep(0.5)
    server.terminate()
    raise SystemExit("mlflow ui did not start within 120 s")


def shoot(chromium: str, url: str, parent: Any, out: Path) -> None:
    """Open the runs view, close the assistant, expand the parent, choose the columns, save the picture."""
    from playwright.sync_api import sync_playwright

    name = parent.info.run_name
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1900, "height": 640})
        page.goto(url)
        page.wait_for_selector(f"text={name}", timeout=60_000)
        close = page.locator("[aria-label='Close']")
        if close.count():
            close.first.click()
        page.locator("[role='row']", has_text=name).first.locator("button").first.click()  # expand
        page.locator("[data-testid=column-selection-dropdown]:visible").first.click()
        search = page.get_by_placeholder("Search columns")
        for column in ("Dataset", "Source", *columns_of(parent)):  # the first two shown: clicked off
            search.fill(column)
            page.wait_for_timeout(300)
            _entry(page, column).click()
        page.keyboard.press("Escape")
        header = page.locator(".ag-header-cell", has_text="Run Name").first.bounding_box()
        if header:  # the run names whole: their column dragged wider
            x, y = header["x"] + header["width"] - 2, header["y"] + header["height"] / 2
            page.mouse.move(x, y)
            page.mouse.down()
            page.mouse.move(x + 160, y, steps=8)
            page.mouse.up()
        page.keyboard.press("Escape")
        page.wait_for_timeout(1500)
        out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(out))
        browser.close()


def _entry(page: Any, column: str) -> Any:
    """The column dropdown's entry of ``column``: the dropdown lists a metric ``v0/x`` under a group ``v0``
    as ``x``, and ``Dataset`` is also the table's own header (the dropdown comes last in the page)."""
    if column in ("Dataset", "Source"):
        return page.get_by_text(column, exact=True).last
    whole = page.get_by_text(column, exact=True)
    return whole.first if whole.count() else page.get_by_text(column.rsplit("/", 1)[-1], exact=True).last


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default=f"sqlite:///{Path.cwd() / 'mlflow.db'}")
    parser.add_argument("--study", default=None)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None or importlib.util.find_spec("playwright") is None:
        print(
            "chromium (Debian: apt-get install chromium) or playwright (pip: the screenshot extra) is not "
            "installed; no screenshot taken"
        )
        return 0
    parent = sweep_parent(MlflowClient(args.store), args.study)
    port = _free_port()
    server = _serve(args.store, port)
    try:
        url = f"http://127.0.0.1:{port}/#/experiments/{parent.info.experiment_id}/runs"
        shoot(chromium, url, parent, args.out)
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(f"the runs table of sweep {parent.data.tags.get('study')!r} ({parent.info.run_id}): {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
