"""The dashboard in a real headless Chromium, for the browser tests, screenshots and benchmarks.

``serve_in_thread(app)`` runs the app on a free loopback port; ``chromium()``
starts Debian's Chromium through its ChromeDriver with the flags CI needs
(no sandbox, no GPU, no network of its own) and a fresh profile.
"""

from __future__ import annotations

import json
import logging
import shutil
import tempfile
import threading
from contextlib import contextmanager
from typing import Iterator

from werkzeug.serving import make_server

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--window-size=1400,1900")


@contextmanager
def serve_in_thread(app) -> Iterator[str]:
    """The app's base URL while it serves from a thread of this process."""
    # Werkzeug logs every request at INFO: thousands of lines in a test run.
    logging.getLogger("werkzeug").setLevel(logging.WARNING)
    server = make_server("127.0.0.1", 0, app.server, threaded=True)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_port}"
    finally:
        server.shutdown()
        thread.join(timeout=10)


@contextmanager
def chromium(width: int = 1400, height: int = 1900):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="rackqc-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--window-size={width},{height}")
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def dom_id(component_id) -> str:
    """The DOM id Dash gives a component id (dict ids become sorted JSON)."""
    if isinstance(component_id, dict):
        return json.dumps(component_id, sort_keys=True, separators=(",", ":"))
    return component_id


def trace_names(driver, component_id) -> list[str]:
    """Names of the traces a dcc.Graph currently draws."""
    return driver.execute_script(
        "const h = document.getElementById(arguments[0]);"
        "const p = h && h.querySelector('.js-plotly-plot');"
        "return p && p.data ? p.data.map(t => t.name) : [];", dom_id(component_id))


def console_errors(driver) -> list[str]:
    """Browser console messages of level SEVERE since the last call."""
    return [e["message"] for e in driver.get_log("browser") if e["level"] == "SEVERE"]


# --- waiting for a page and reading it ---------------------------------------------------------

TIMEOUT_S = 120


def wait(driver, condition, what: str, timeout: float = TIMEOUT_S):
    """``condition(driver)`` once it is truthy, polled every 0.2 s; TimeoutException naming ``what``."""
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, timeout, poll_frequency=0.2).until(lambda d: condition(d), message=what)


def text_of(driver, component_id) -> str:
    """The visible text of a component ('' while it is not on the page)."""
    return driver.execute_script("const e = document.getElementById(arguments[0]); return e ? e.innerText : '';",
                                 dom_id(component_id))


def idle(driver) -> bool:
    """No loading spinner left: every callback of the page, background ones included, has answered."""
    return driver.execute_script("return !document.querySelector('.dash-spinner, .dash-spinner-container, "
                                 ".dash-default-spinner, .dash-dot-spinner, .dash-graph-spinner');")


def grid_cells(driver, grid: str, column: str) -> list[str]:
    """The texts of one column's cells, top to bottom (pinned columns included)."""
    return driver.execute_script(
        "const rows = Array.from(document.querySelectorAll('#' + arguments[0] + ' .ag-row'));"
        "const cells = rows.map(r => [Number(r.getAttribute('row-index')), r.querySelector("
        "'[col-id=\"' + arguments[1] + '\"]')]).filter(x => x[1]);"
        "cells.sort((a, b) => a[0] - b[0]); return cells.map(x => x[1].innerText.trim());", grid, column)
