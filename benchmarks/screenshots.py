"""Screenshots of every dashboard page over the committed demo plant, for docs/dashboard.md.

    python benchmarks/screenshots.py [--out docs/img]

Runs the demo's nightly job into a temporary folder, serves the dashboard from
this process, and photographs each page in headless Chromium once it has
settled (the Diagnose page with the hidden effect switched on).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from rackqc.cli.demo import run_demo
from rackqc.config import Settings
from rackqc.dashboard import ids
from rackqc.dashboard.app import create_app

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the browser helpers live with the tests
from headless import chromium, dom_id, serve_in_thread, trace_names

SERIAL = "GS26-00002"
WIDTH = 1400
_IDLE = ("return !document.querySelector('.dash-spinner, .dash-spinner-container, .dash-default-spinner, "
         ".dash-graph-spinner') && !document.title.startsWith('Updating');")


def until(driver, condition, timeout_s: float = 120.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition(driver)
        if value:
            return value
        time.sleep(0.2)
    raise TimeoutError("page did not settle")


def settle(driver) -> None:
    until(driver, lambda d: d.execute_script(_IDLE))
    time.sleep(1.0)   # the last plot's transition
    until(driver, lambda d: d.execute_script(_IDLE))


def text(driver, component_id) -> str:
    return driver.execute_script("const e = document.getElementById(arguments[0]); return e ? e.innerText : '';",
                                 dom_id(component_id))


def photograph(driver, path: Path) -> None:
    height = driver.execute_script("return document.documentElement.scrollHeight")
    driver.set_window_size(WIDTH, min(height + 40, 4000))
    driver.execute_script("window.scrollTo(0, 0);")
    time.sleep(0.5)
    driver.save_screenshot(str(path))
    driver.set_window_size(WIDTH, 1000)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "img")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="rackqc-screenshots-"))
    try:
        run_demo(work / "data")
        app = create_app(Settings.load(data_dir=work / "data"), cache_dir=work / "cache")
        with serve_in_thread(app) as url, chromium(width=WIDTH, height=1000) as driver:
            driver.get(url + "/")
            until(driver, lambda d: "pass" in text(d, ids.OV_KPIS))
            settle(driver)
            photograph(driver, args.out / "dashboard-overview.png")

            driver.get(f"{url}/gear-set?serial={SERIAL}")
            until(driver, lambda d: any(n.startswith("analytical + effects")
                                        for n in trace_names(d, ids.graph(ids.GS_TRACES))))
            settle(driver)
            photograph(driver, args.out / "dashboard-gear-set.png")

            driver.get(f"{url}/diagnose?serial={SERIAL}")
            until(driver, lambda d: "baseline model" in text(d, ids.DG_ERROR_TEXT))
            driver.find_element("css selector", f"#{ids.DG_SWITCHES} input[value='pinion_runout']").click()
            until(driver, lambda d: "→" in text(d, ids.DG_ERROR_TEXT))
            driver.find_element("id", ids.DG_POP_RUN).click()
            until(driver, lambda d: "diagnosed" in text(d, ids.DG_POP_STATUS))
            settle(driver)
            photograph(driver, args.out / "dashboard-diagnose.png")

            driver.get(url + "/models")
            until(driver, lambda d: "effects added in order" in text(d, ids.MD_STATUS), timeout_s=300)
            settle(driver)
            photograph(driver, args.out / "dashboard-models.png")

            driver.get(url + "/statistics")
            until(driver, lambda d: "graded" in text(d, ids.ST_STATUS))
            settle(driver)
            photograph(driver, args.out / "dashboard-statistics.png")
        print(f"screenshots in {args.out}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
