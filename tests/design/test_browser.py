"""The Tolerance page in headless Chromium over the generated plant of tests/toleranceplant.py."""

from __future__ import annotations

import shutil

import pytest

from rackqc.dashboard import ids

from headless import CHROMEDRIVER, CHROMIUM, console_errors, dom_id, text_of, trace_names
from headless import wait as wait_s

pytestmark = [pytest.mark.browser, pytest.mark.slow,
              pytest.mark.skipif(not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)),
                                 reason="needs Debian's chromium and chromium-driver (scripts/run-tests.sh)")]
TIMEOUT_S = 240


def wait(driver, condition, what: str):
    """The shared wait with this page's longer timeout: the Monte Carlo runs in a background callback."""
    return wait_s(driver, condition, what, TIMEOUT_S)


@pytest.fixture(scope="module")
def app_url(plant_store, tmp_path_factory):
    from rackqc.config import Settings
    from rackqc.dashboard.app import create_app

    from headless import serve_in_thread

    app = create_app(Settings.load(data_dir=plant_store.data, db=plant_store.db),
                     cache_dir=tmp_path_factory.mktemp("tolerance-cache"))
    with serve_in_thread(app) as url:
        yield url


@pytest.fixture(scope="module")
def page(app_url):
    """The page module, as Dash imported it (a page registers itself only under a running app)."""
    import sys

    return next(m for name, m in sys.modules.items() if name.endswith("pages.tolerance"))


@pytest.fixture(scope="module")
def browser():
    from headless import chromium

    with chromium() as driver:
        yield driver


def shapes(driver, component_id) -> int:
    return driver.execute_script("const h = document.getElementById(arguments[0]);"
                                 "const p = h && h.querySelector('.js-plotly-plot');"
                                 "return p && p.layout && p.layout.shapes ? p.layout.shapes.length : 0;",
                                 dom_id(component_id))


def test_tolerance_page_runs_and_reruns_the_what_if(browser, app_url, page):
    from selenium.webdriver.common.by import By

    browser.get(app_url + "/tolerance")
    wait(browser, lambda d: "racks of the class" in trace_names(d, ids.graph(page.YIELD)), "the yield curve")
    status = text_of(browser, page.STATUS)
    assert f"{page.DEFAULT_SAMPLES} racks per class" in status and "Stored yield" in status
    # The target line, the plant's band and the stored line.
    assert shapes(browser, ids.graph(page.YIELD)) == 3
    assert trace_names(browser, ids.graph(page.SHARES)) == ["share"]
    first = text_of(browser, page.WHAT_IF_TEXT)
    assert "helix at class 6" in first and "stopped at the CMM" in first

    # Another class for the what-if, then Run: the text follows the control.
    browser.find_element(By.CSS_SELECTOR, f"#{page.WHAT_IF_CLASS} input[value='9']").click()
    browser.find_element(By.ID, page.RUN).click()
    wait(browser, lambda d: "helix at class 9" in text_of(d, page.WHAT_IF_TEXT), "the what-if at class 9")
    assert console_errors(browser) == []
