"""Page by page, what a plant engineer needs each morning, in headless Chromium (issue 17):
verdicts first, the serial in the URL, links between the pages, plant words and units."""

from __future__ import annotations

import shutil
from contextlib import contextmanager
from urllib.parse import parse_qs, urlparse

import pytest

from rackqc.dashboard import ids

from headless import CHROMEDRIVER, CHROMIUM, console_errors, dom_id, grid_cells, idle, text_of, trace_names, wait

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)),
                                 reason="needs Debian's chromium and chromium-driver (scripts/run-tests.sh)")]

GRID_ROWS = ("return Array.from(document.querySelectorAll('#' + arguments[0] + ' .ag-center-cols-container .ag-row'))"
             ".filter(r => r.innerText.trim()).length;")


def retype(box, text: str) -> None:
    """Replace an input's text as a user does (WebElement.clear() bypasses React's change event)."""
    from selenium.webdriver.common.keys import Keys

    box.send_keys(Keys.CONTROL, "a")
    box.send_keys(Keys.BACKSPACE)
    box.send_keys(text)


def query_serial(driver) -> str | None:
    return (parse_qs(urlparse(driver.current_url).query).get("serial") or [None])[0]


def layout_of(driver, component_id) -> dict:
    return driver.execute_script(
        "const h = document.getElementById(arguments[0]); const p = h && h.querySelector('.js-plotly-plot');"
        "return p && p._fullLayout ? JSON.parse(JSON.stringify({annotations: p.layout.annotations || [],"
        " yaxis: p.layout.yaxis, xaxis: p.layout.xaxis})) : null;", dom_id(component_id))


#: Installed before a page's own scripts: every callback request's output and when it was sent
#: (ms since navigation), and when the Overview's first row with a serial link was on the screen.
_REQUESTS = """
window.__asked = [];
const fetched = window.fetch;
window.fetch = function(url, options) {
    if (String(url).includes('_dash-update-component') && options && options.body) {
        try { window.__asked.push([performance.now(), JSON.parse(options.body).output]); } catch (e) {}
    }
    return fetched.apply(this, arguments);
};
new MutationObserver(() => {
    if (!window.__rows_at && document.querySelector("#%s .ag-cell[col-id='serial'] a")) {
        window.__rows_at = performance.now();
    }
}).observe(document, {subtree: true, childList: true});
""" % ids.OV_GRID


@contextmanager
def requests_logged(driver):
    """While inside, every page load records its callback requests (:data:`_REQUESTS`)."""
    hook = driver.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": _REQUESTS})["identifier"]
    try:
        yield
    finally:
        driver.execute_cdp_cmd("Page.removeScriptToEvaluateOnNewDocument", {"identifier": hook})


def asked(driver) -> list[tuple[float, str]]:
    """(ms since navigation, output) of every callback request of this page load."""
    return [(t, output) for t, output in driver.execute_script("return window.__asked || [];")]


# --- 1. verdicts first ------------------------------------------------------------------------

def test_overview_opens_with_the_trend_and_the_first_rows_in_its_layout(browser, app_url, failing_serial):
    """No round trip before the page's first view (issue 17's warm limit over a year): the trend
    and the first block of rows come with the layout; the night's panels ask once they are shown."""
    with requests_logged(browser):
        browser.get(app_url + "/")
        wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) > 1, "the table's first rows")
        wait(browser, lambda d: "pass" in text_of(d, ids.OV_KPIS), "the night's verdicts")
        requests = asked(browser)
        rows_at = browser.execute_script("return window.__rows_at;")
    outputs = [output for _, output in requests]
    assert not [o for o in outputs if "getRowsResponse" in o]            # the rows came with the layout
    assert not [o for o in outputs if ids.OV_TREND in o and ids.OV_KPIS not in o]   # so did the trend
    assert "gear sets" in trace_names(browser, ids.graph(ids.OV_TREND))
    assert grid_cells(browser, ids.OV_GRID, "serial")[0] == failing_serial   # failures first, as the server sorts
    night = [t for t, o in requests if ids.OV_KPIS in o]
    assert night and min(night) > rows_at                               # the night waited for the rows
    assert console_errors(browser) == []


def test_overview_trend_by_station_is_drawn_on_request(browser, app_url, plant_store):
    """The layout draws the trend by day; "Trend by" station asks the server for that one."""
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{plant_store / 'rackqc.sqlite'}")
    with engine.connect() as conn:
        stations = {s for (s,) in conn.execute(text("SELECT DISTINCT station FROM bench_runs"))}
    engine.dispose()
    script = ("const h = document.getElementById(arguments[0]); const p = h && h.querySelector('.js-plotly-plot');"
              "return p && p.data && p.data.length ? p.data[0].x : null;")
    browser.get(app_url + "/")
    days = wait(browser, lambda d: d.execute_script(script, dom_id(ids.graph(ids.OV_TREND))), "the trend by day")
    assert all(len(day) == 10 and day[4] == "-" for day in days)         # ISO test days
    browser.find_element("css selector", f"#{ids.OV_TREND_BY} input[value='station']").click()
    groups = wait(browser, lambda d: (x := d.execute_script(script, dom_id(ids.graph(ids.OV_TREND)))) and
                  set(x) == stations and x, "the trend by station")
    assert set(groups) == stations
    assert console_errors(browser) == []


def test_overview_asks_the_server_for_the_rows_once_the_search_is_cleared(browser, app_url, serial):
    """The layout's rows answer the first request only: the same block asked again (the search
    cleared) comes from the server, as the store holds it now."""
    from selenium.webdriver.common.keys import Keys

    with requests_logged(browser):
        browser.get(app_url + "/")
        wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) > 1, "every gear set in the table")
        every = grid_cells(browser, ids.OV_GRID, "serial")
        box = browser.find_element("id", ids.OV_SEARCH)
        box.send_keys(serial, Keys.ENTER)
        wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) == 1, "the table narrowed to the match")
        retype(box, "")
        box.send_keys(Keys.ENTER)
        wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) > 1, "every gear set back")
        rows_asked = [o for _, o in asked(browser) if "getRowsResponse" in o]
    assert grid_cells(browser, ids.OV_GRID, "serial") == every
    assert len(rows_asked) == 2                                          # the search's block and the cleared one
    assert console_errors(browser) == []


def test_overview_search_filters_the_table(browser, app_url, serial):
    from selenium.webdriver.common.keys import Keys

    browser.get(app_url + "/")
    wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) > 1, "every gear set in the table")
    box = browser.find_element("id", ids.OV_SEARCH)
    box.send_keys(serial, Keys.ENTER)
    wait(browser, lambda d: "1 gear set match" in text_of(d, ids.OV_SEARCH_MESSAGE), "the search's answer")
    wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) == 1, "the table narrowed to the match")
    assert grid_cells(browser, ids.OV_GRID, "serial") == [serial]
    assert console_errors(browser) == []


def test_overview_lists_failures_first_with_class_and_failing_checks(browser, app_url, failing_serial):
    browser.get(app_url + "/")
    verdicts = wait(browser, lambda d: (v := grid_cells(d, ids.OV_GRID, "verdict_rank")) and len(v) > 1 and v,
                    "the verdict column")
    assert verdicts[0] == "FAIL" and "FAIL" not in verdicts[1:]
    assert grid_cells(browser, ids.OV_GRID, "serial")[0] == failing_serial
    failing = grid_cells(browser, ids.OV_GRID, "failing_text")[0]
    assert "ISO 1328-1 class 9 (limit ≤ 8)" in failing
    assert grid_cells(browser, ids.OV_GRID, "iso_class")[0] == "9"
    headers = browser.execute_script(f"return document.querySelector('#{ids.OV_GRID}').innerText;")
    for words in ("Verdict", "Failing checks", "ISO 1328-1 class", "yoke travel pp (µm)", "pinion torque max (N·m)",
                  "rack force max |·| (N)"):
        assert words in headers
    assert console_errors(browser) == []


def test_failing_gear_set_opens_with_a_fail_badge_and_limits_on_its_plot(browser, app_url, failing_serial):
    browser.get(f"{app_url}/gear-set?serial={failing_serial}")
    wait(browser, lambda d: text_of(d, ids.GS_VERDICT) == "FAIL", "the FAIL badge")
    badge = text_of(browser, ids.GS_BADGE)
    assert "ISO 1328-1 class 9 (limit ≤ 8)" in badge and "class 9 is worse than class 8" in badge
    # The badge is what the page opens with: above the plot, within the first screen.
    top = browser.execute_script("return document.getElementById(arguments[0]).getBoundingClientRect().top;",
                                 ids.GS_BADGE)
    assert top < 400
    names = wait(browser, lambda d: (n := trace_names(d, ids.graph(ids.GS_TRACES))) and
                 any(x.startswith("limit") for x in n) and n, "the limits on the traces")
    assert "limit (peak-to-peak 100 µm), stroke +y" in names and "limit (peak-to-peak 0.12 deg), stroke −y" in names
    assert "stored" in text_of(browser, ids.GS_HEADER)   # read, not recomputed
    assert console_errors(browser) == []


def test_pinion_drive_shows_torque_as_its_main_plot(browser, app_url, serial):
    browser.get(f"{app_url}/gear-set?serial={serial}")
    wait(browser, lambda d: trace_names(d, ids.graph(ids.GS_TRACES)), "the rack-drive traces")
    browser.find_element("css selector", f"#{ids.GS_TEST} input[value='pinion_drive']").click()
    wait(browser, lambda d: (layout := layout_of(d, ids.graph(ids.GS_TRACES))) and
         (layout["yaxis"] or {}).get("title", {}).get("text") == "pinion torque (N·m)", "torque on the main plot")
    names = trace_names(browser, ids.graph(ids.GS_TRACES))
    assert "measured, stroke +y" in names and any(n.startswith("limit (|pinion torque|") for n in names)
    assert console_errors(browser) == []


# --- 2. the serial in the URL, links both ways ------------------------------------------------------

def test_show_puts_the_serial_in_the_url_and_a_reload_keeps_it(browser, app_url, serial, failing_serial):
    browser.get(f"{app_url}/gear-set?serial={serial}")
    wait(browser, lambda d: serial in text_of(d, ids.GS_BADGE), "the first gear set")
    retype(browser.find_element("id", ids.GS_SERIAL), failing_serial)
    browser.find_element("id", ids.GS_GO).click()
    wait(browser, lambda d: query_serial(d) == failing_serial, "the new serial in the address bar")
    browser.refresh()
    wait(browser, lambda d: failing_serial in text_of(d, ids.GS_BADGE), "the same gear set after a reload")
    assert browser.find_element("id", ids.GS_SERIAL).get_attribute("value") == failing_serial
    assert console_errors(browser) == []


def test_links_lead_round_the_pages_for_the_same_gear_set(browser, app_url, serial):
    browser.get(f"{app_url}/gear-set?serial={serial}")
    wait(browser, lambda d: d.find_elements("id", "link-diagnose"), "the links of the gear-set page")
    browser.find_element("id", "link-diagnose").click()
    wait(browser, lambda d: urlparse(d.current_url).path == "/diagnose" and query_serial(d) == serial,
         "the Diagnose page of the same serial")
    box = wait(browser, lambda d: d.find_elements("id", ids.DG_SERIAL), "the Diagnose page drawn")[0]
    assert box.get_attribute("value") == serial
    wait(browser, lambda d: d.find_elements("id", "link-models"), "the links of the Diagnose page")
    browser.find_element("id", "link-models").click()
    wait(browser, lambda d: serial in text_of(d, ids.MD_SERIAL), "the Models page of the same serial")
    assert "analytical" in text_of(browser, ids.MD_SERIAL)
    browser.find_element("id", "link-overview").click()
    wait(browser, lambda d: d.execute_script(GRID_ROWS, ids.OV_GRID) == 1, "the Overview narrowed to it")
    assert grid_cells(browser, ids.OV_GRID, "serial") == [serial]
    # And back: the serial in the table opens its gear-set page.
    browser.find_element("css selector", f"#{ids.OV_GRID} [col-id='serial'] a").click()
    wait(browser, lambda d: urlparse(d.current_url).path == "/gear-set" and serial in text_of(d, ids.GS_BADGE),
         "the gear-set page from the table")
    browser.find_element("id", "link-models").click()
    wait(browser, lambda d: serial in text_of(d, ids.MD_SERIAL), "Models from the gear-set page")
    browser.find_element("id", "link-gear-set").click()
    wait(browser, lambda d: urlparse(d.current_url).path == "/gear-set" and serial in text_of(d, ids.GS_BADGE),
         "the gear-set page from Models")
    assert console_errors(browser) == []


def test_diagnose_puts_its_serial_in_the_url_and_answers_a_typo_at_once(browser, app_url, serial):
    browser.get(f"{app_url}/diagnose")
    wait(browser, lambda d: "Type a gear-set serial" in text_of(d, ids.DG_MESSAGE), "the page's callbacks ready")
    box = browser.find_element("id", ids.DG_SERIAL)
    box.send_keys("GS26-0000X")
    browser.find_element("id", ids.DG_GO).click()
    # A plain callback answers: no background job is started for a serial that is not there.
    wait(browser, lambda d: "No gear set 'GS26-0000X'" in text_of(d, ids.DG_MESSAGE), "the typo reported", timeout=5)
    retype(box, serial)
    browser.find_element("id", ids.DG_GO).click()
    wait(browser, lambda d: query_serial(d) == serial, "the serial in the address bar")
    params = wait(browser, lambda d: (p := grid_cells(d, ids.DG_CANDIDATES, "parameters")) and p, "the candidates")
    # Units as the plant writes them, and every verdict with its reason.
    assert any("e = " in p and "µm" in p for p in params) and not any(" um" in p for p in params)
    reasons = grid_cells(browser, ids.DG_CANDIDATES, "why")
    assert any(r.startswith("missing: ΔBIC") for r in reasons)
    assert all(r.startswith(("missing", "not missing")) for r in reasons)
    wait(browser, idle, "the diagnosis done")
    assert console_errors(browser) == []


def test_population_bars_are_sorted_and_say_their_n(browser, app_url):
    browser.get(f"{app_url}/diagnose")
    button = wait(browser, lambda d: d.find_element("id", ids.DG_POP_RUN), "the population button")
    button.click()
    layout = wait(browser, lambda d: (lay := layout_of(d, ids.graph(ids.DG_POPULATION))) and
                  (lay["xaxis"] or {}).get("categoryarray") and lay, "the population bars", timeout=300)
    groups = layout["xaxis"]["categoryarray"]
    assert groups and all("(n = " in g for g in groups)
    assert sum(int(g.rsplit("n = ", 1)[1].rstrip(")")) for g in groups) > 1
    assert console_errors(browser) == []


# --- 3. plant words, capability highlighted --------------------------------------------------------

def test_statistics_in_plant_words_with_low_capability_highlighted(browser, app_url):
    browser.get(f"{app_url}/statistics")
    names = wait(browser, lambda d: (c := grid_cells(d, ids.ST_CAPABILITY_TABLE, "characteristic")) and c,
                 "the capability table")
    assert "helix angle L" in names and "HELIX_L" not in names
    assert len(names) == 6   # every characteristic on the screen, none scrolled away
    cells = browser.execute_script(
        "return Array.from(document.querySelectorAll('#' + arguments[0] + ' [col-id=\"cpk\"].ag-cell'))"
        ".map(c => [c.innerText.trim(), c.classList.contains('cpk-low')]);", ids.ST_CAPABILITY_TABLE)
    assert cells
    for value, highlighted in cells:
        assert highlighted == (value != "" and float(value) < 1.33), (value, highlighted)
    unit_cells = grid_cells(browser, ids.ST_CAPABILITY_TABLE, "unit")
    assert "µm" in unit_cells and "um" not in unit_cells
    assert console_errors(browser) == []


# --- 4. read, not recomputed --------------------------------------------------------------------

def test_models_chart_comes_from_the_stored_versions(browser, app_url):
    browser.get(f"{app_url}/models")
    graph = ids.graph(ids.MD_VERSIONS + "-ladder")
    names = wait(browser, lambda d: trace_names(d, graph), "the stored error-by-effect chart", timeout=10)
    assert "median" in names
    # Nothing is recomputed until asked.
    assert "press 'Recompute'" in browser.execute_script(
        "return document.getElementById(arguments[0]).innerText;", dom_id(ids.graph(ids.MD_LADDER)))
    assert console_errors(browser) == []
