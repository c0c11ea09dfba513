"""Screenshots of every dashboard page over the committed demo plant, for docs/dashboard.md.

    python benchmarks/screenshots.py [--out docs/img]

Runs the demo's nightly job into a temporary folder, stores the model version
with the demo's hidden effect (``rackqc compute --effects pinion_runout``) so the
Models page has an error-by-effect chart to read, serves the dashboard from this
process, and photographs each page in headless Chromium once it has settled: the
Overview, the gear set that fails (its badge, the multibody roll explained), the
Diagnose page of a gear set (its stored diagnosis, the concluded effects switched on, the
night's stored population), the Models page of the same gear set, and Statistics with
every row of its table.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

from sqlalchemy import text as sql

from rackqc.cli.demo import run_demo
from rackqc.config import Settings
from rackqc.dashboard import ids
from rackqc.dashboard.app import create_app
from rackqc.db.engine import make_engine
from rackqc.db.series import SeriesStore
from rackqc.pipeline.compute import compute
from rackqc.pipeline.compute.effects import effects_version
from rackqc.pipeline.compute.versions import baseline

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the browser helpers live with the tests
from headless import chromium, dom_id, serve_in_thread, trace_names

SERIAL = "GS26-00002"
HIDDEN = ["pinion_runout"]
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
    """The whole page: the window grown until the page's height stops changing (a grid with
    autoHeight lays its rows out again for each new window, so one measurement cut the Statistics
    table off)."""
    height = 0
    for _ in range(8):
        now = driver.execute_script("return Math.max(document.documentElement.scrollHeight, "
                                    "document.body.scrollHeight)")
        if now == height:
            break
        height = now
        driver.set_window_size(WIDTH, min(height + 140, 6000))   # + the window's own frame
        time.sleep(1.0)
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
        settings = Settings.load(data_dir=work / "data")
        engine = make_engine(settings.db_url)
        compute(engine, SeriesStore(settings.series_root), [effects_version(baseline("analytical"), HIDDEN)])
        with engine.connect() as conn:
            failing = conn.execute(sql("SELECT min(gear_set_serial) FROM quality_flags WHERE source = 'measured' "
                                       "AND status = 'fail'")).scalar() or SERIAL
        engine.dispose()
        app = create_app(settings, cache_dir=work / "cache")
        with serve_in_thread(app) as url, chromium(width=WIDTH, height=1000) as driver:
            driver.get(url + "/")
            until(driver, lambda d: "pass" in text(d, ids.OV_KPIS))
            settle(driver)
            photograph(driver, args.out / "dashboard-overview.png")

            driver.get(f"{url}/gear-set?serial={failing}")
            # The stored version with the hidden effect is drawn; the page fits none of its own beside it.
            until(driver, lambda d: any(n.startswith("analytical+")
                                        for n in trace_names(d, ids.graph(ids.GS_TRACES))))
            until(driver, lambda d: "stored model version" in text(d, ids.GS_MULTIBODY_STATUS).lower())
            # The demo's night predicted with both models: the multibody roll and why it has spikes.
            until(driver, lambda d: d.find_elements("id", ids.GS_ROLL_EXPLANATION))
            settle(driver)
            photograph(driver, args.out / "dashboard-gear-set.png")

            driver.get(f"{url}/diagnose?serial={SERIAL}")
            until(driver, lambda d: "→" in text(d, ids.DG_ERROR_TEXT))   # the concluded effects start ticked
            until(driver, lambda d: "stored diagnosis" in text(d, ids.DG_MESSAGE))
            until(driver, lambda d: "stored them" in text(d, ids.DG_POP_STATUS))   # read from the night
            settle(driver)
            photograph(driver, args.out / "dashboard-diagnose.png")

            driver.get(f"{url}/models?serial={SERIAL}")
            until(driver, lambda d: trace_names(d, ids.graph(ids.MD_VERSIONS + "-ladder")))
            settle(driver)
            photograph(driver, args.out / "dashboard-models.png")

            driver.get(url + "/statistics")
            until(driver, lambda d: "graded" in text(d, ids.ST_STATUS))
            # The capability grid grows to its rows: photograph once every row is there.
            until(driver, lambda d: d.execute_script(
                "return document.querySelectorAll('#' + arguments[0] + ' .ag-center-cols-container .ag-row')"
                ".length >= 6;", ids.ST_CAPABILITY_TABLE))
            settle(driver)
            photograph(driver, args.out / "dashboard-statistics.png")
        print(f"screenshots in {args.out}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
