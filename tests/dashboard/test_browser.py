"""The dashboard in headless Chromium over a store built from a generated plant (hidden pinion runout)."""

from __future__ import annotations

import re
import shutil

import pytest

from rackqc.dashboard import ids

from headless import CHROMEDRIVER, CHROMIUM, console_errors, dom_id, idle, text_of, trace_names, wait

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)),
                                 reason="needs Debian's chromium and chromium-driver (scripts/run-tests.sh)")]

PAGES = {"/": ids.graph(ids.OV_TREND), "/gear-set": ids.GS_MESSAGE, "/diagnose": ids.DG_MESSAGE,
         "/models": ids.graph(ids.MD_LADDER), "/statistics": ids.graph(ids.ST_CAPABILITY)}


@pytest.mark.parametrize("path", list(PAGES))
def test_page_loads_without_console_errors(browser, app_url, path):
    browser.get(app_url + path)
    wait(browser, lambda d: d.execute_script("return !!document.getElementById(arguments[0])", dom_id(PAGES[path])),
         f"{path} renders")
    wait(browser, idle, f"{path} settles")
    assert console_errors(browser) == []
    assert "Error" not in browser.title


def test_overview_judges_the_night(browser, app_url):
    browser.get(app_url + "/")
    wait(browser, lambda d: "pass" in text_of(d, ids.OV_KPIS), "the night's verdicts")
    assert "gear sets tested on" in text_of(browser, ids.OV_KPIS)
    wait(browser, lambda d: trace_names(d, ids.graph(ids.OV_WORST)), "the worst gear sets")
    rows = wait(browser, lambda d: d.find_elements("css selector", f"#{ids.OV_GRID} .ag-row"), "table rows")
    assert rows
    assert console_errors(browser) == []


def test_gear_set_draws_measured_and_predicted(browser, app_url, serial):
    browser.get(f"{app_url}/gear-set?serial={serial}")
    names = wait(browser, lambda d: (n := trace_names(d, ids.graph(ids.GS_TRACES))) and
                 any(x.startswith("analytical") for x in n) and n, "measured and predicted traces")
    for source in ("measured", "analytical"):
        assert f"{source}, stroke +y" in names and f"{source}, stroke −y" in names
    # The effects the diagnosis finds missing join the plot once the background fit is done.
    wait(browser, lambda d: any(n.startswith("analytical + effects") for n in trace_names(d, ids.graph(ids.GS_TRACES))),
         "the prediction with effects")
    assert "pass" in text_of(browser, ids.GS_FLAGS) or "fail" in text_of(browser, ids.GS_FLAGS)
    assert trace_names(browser, ids.graph(ids.GS_CMM))
    assert console_errors(browser) == []


@pytest.mark.parametrize("bad", ["NO-SUCH-SERIAL", "'; DROP TABLE gear_sets; --", "%"])
def test_bad_serial_in_the_search_shows_a_clear_message(browser, app_url, bad):
    from selenium.webdriver.common.keys import Keys

    browser.get(app_url + "/")
    box = wait(browser, lambda d: d.find_element("id", ids.OV_SEARCH), "search box")
    box.send_keys(bad, Keys.ENTER)
    message = wait(browser, lambda d: d.find_elements("css selector", f"#{ids.OV_SEARCH_MESSAGE} .message-error"),
                   "an error message")[0].text
    assert bad in message and ("No gear set matches" in message or "is not a gear-set serial" in message)
    browser.get(f"{app_url}/gear-set?serial={bad.replace('%', '%25').replace(' ', '%20')}")
    message = wait(browser, lambda d: d.find_elements("css selector", f"#{ids.GS_MESSAGE} .message-error"),
                   "an error message on the gear-set page")[0].text
    assert "No gear set" in message and bad in message
    assert console_errors(browser) == []


def _error_numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"(\d+(?:\.\d+)?(?:e-?\d+)?) µm", text)]


def test_switching_on_the_hidden_effect_lowers_the_displayed_error(browser, app_url, serial):
    browser.get(f"{app_url}/diagnose?serial={serial}")
    # The effect the diagnosis concludes missing starts ticked: the page opens with its error already lowered.
    wait(browser, lambda d: "→" in text_of(d, ids.DG_ERROR_TEXT), "the error with the concluded effect on")
    assert "pinion_runout" in text_of(browser, ids.DG_MESSAGE)   # the diagnosis names the hidden effect
    switch = browser.find_element("css selector", f"#{ids.DG_SWITCHES} input[value='pinion_runout']")
    assert switch.is_selected()
    baseline, after = _error_numbers(text_of(browser, ids.DG_ERROR_TEXT))[:2]
    switch.click()
    wait(browser, lambda d: "baseline model" in text_of(d, ids.DG_ERROR_TEXT), "the baseline error")
    before = _error_numbers(text_of(browser, ids.DG_ERROR_TEXT))[0]
    switch.click()
    wait(browser, lambda d: "→" in text_of(d, ids.DG_ERROR_TEXT), "the error with the effect switched on again")
    assert baseline == pytest.approx(before)
    assert after < 0.5 * before
    names = wait(browser, lambda d: (n := trace_names(d, ids.graph(ids.DG_ERROR))) and len(n) >= 2 and n,
                 "before and after on one plot")
    assert "baseline" in names and any("pinion_runout" in n for n in names)
    assert {"residual before", "residual after"} <= set(trace_names(browser, ids.graph(ids.DG_ANGLE)))
    assert console_errors(browser) == []


def test_zoom_redraws_the_visible_range_at_full_resolution(browser, app_url, serial):
    browser.get(f"{app_url}/gear-set?serial={serial}")
    graph = dom_id(ids.graph(ids.GS_TRACES))
    wait(browser, lambda d: any(n.startswith("analytical + effects") for n in trace_names(d, ids.graph(ids.GS_TRACES))),
         "every trace")
    browser.execute_script("Plotly.relayout(document.getElementById(arguments[0]).querySelector('.js-plotly-plot'),"
                           " {'xaxis.range': [-5, 5]});", graph)
    span = ("const p = document.getElementById(arguments[0]).querySelector('.js-plotly-plot');"
            "const x = Array.from(p._fullData[0].x); return [Math.min(...x), Math.max(...x), x.length];")
    lo, hi, n = wait(browser, lambda d: (v := d.execute_script(span, graph)) and None not in v and v[1] - v[0] < 11
                     and v, "the zoomed range from the server")
    assert -5 <= lo and hi <= 5 and n > 100
    assert console_errors(browser) == []


def test_every_plot_exports_png_and_csv(browser, app_url, serial, tmp_path):
    browser.execute_cdp_cmd("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(tmp_path)})
    browser.get(f"{app_url}/gear-set?serial={serial}")
    wait(browser, lambda d: any(n.startswith("analytical + effects") for n in trace_names(d, ids.graph(ids.GS_TRACES))),
         "every trace")
    for kind in (ids.CSV_BUTTON, ids.PNG_BUTTON):
        browser.execute_script("document.getElementById(arguments[0]).click();",
                               dom_id({"type": kind, "graph": ids.GS_TRACES}))
    csv = wait(browser, lambda d: next(iter(tmp_path.glob("rackqc-gear-set-traces.csv")), None), "the CSV file")
    wait(browser, lambda d: next(iter(tmp_path.glob("rackqc-gear-set-traces.png")), None), "the PNG file")
    import pandas as pd

    frame = pd.read_csv(csv)
    # The full-resolution series the server kept, not the downsampled plot, headed in words and units.
    assert {"rack position [mm]", "measured yoke travel [µm]", "analytical yoke travel [µm]",
            "measured rack roll [deg]"} <= set(frame.columns)
    assert len(frame) > 2 * 600
    # Rounded to the channel's resolution (0.01 µm, 1e-5 deg): no float noise in the file.
    raw = csv.read_text(encoding="utf-8").splitlines()[1:50]
    header = csv.read_text(encoding="utf-8").splitlines()[0].split(",")
    yoke, roll = header.index("measured yoke travel [µm]"), header.index("measured rack roll [deg]")
    for line in raw:
        cells = line.split(",")
        assert len(cells[yoke].partition(".")[2]) <= 2 and len(cells[roll].partition(".")[2]) <= 5, line
    assert console_errors(browser) == []
