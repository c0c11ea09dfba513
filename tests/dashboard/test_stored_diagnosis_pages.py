"""The pages show the night's stored diagnoses, in headless Chromium (issues 15.3, 17.4, 13): the stored
report with its versions, a model-form finding in plant words, a population warning, the missing
effects on the Overview, what the page computes when nothing is stored, and the multibody roll
explained beside its trace.

The store is the dashboard plant after the nightly job, copied, with its stored diagnoses edited in
SQL the way the diagnosis stage would write them for a plant whose baseline is wrong: one gear set's
report gains a model-form finding, every gear set's runout the same size (as a model error, not
independent pinions, gives), one gear set's diagnosis removed. What the page shows of those edits
can only come from the store: a recomputation would find none of them.
"""

from __future__ import annotations

import json
import shutil

import pytest
from sqlalchemy import create_engine, text

from rackqc.dashboard import ids
from rackqc.physics.multibody.model import ROLL_EXPLANATION

from headless import CHROMEDRIVER, CHROMIUM, console_errors, grid_cells, idle, text_of, trace_names, wait

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not (shutil.which(CHROMIUM) and shutil.which(CHROMEDRIVER)),
                                 reason="needs Debian's chromium and chromium-driver (scripts/run-tests.sh)")]

MODEL_FORM = {"channel": "roll", "domain": "model_form", "fraction_of_residual": 0.8,
              "description": "the roll follows the prediction with a gain rising 0.5 per stroke half-length"}


@pytest.fixture(scope="module")
def edited(plant_store, tmp_path_factory):
    """(data folder, the gear set with the model-form finding, the one without a stored diagnosis)."""
    data = tmp_path_factory.mktemp("stored-diagnoses") / "store"
    shutil.copytree(plant_store, data)
    engine = create_engine(f"sqlite:///{data / 'rackqc.sqlite'}")
    with engine.begin() as conn:
        serials = [s for (s,) in conn.execute(text("SELECT gear_set_serial FROM diagnoses ORDER BY gear_set_serial"))]
        shaped, undiagnosed = serials[0], serials[-1]
        report, unexplained = conn.execute(text("SELECT report, unexplained FROM diagnoses WHERE gear_set_serial = :s"),
                                           {"s": shaped}).one()
        report = json.loads(report)
        report["unexplained"].insert(0, MODEL_FORM)
        conn.execute(text("UPDATE diagnoses SET report = :r, unexplained = :u, n_unexplained = n_unexplained + 1 "
                          "WHERE gear_set_serial = :s"),
                     {"r": json.dumps(report), "u": json.dumps([MODEL_FORM, *json.loads(unexplained)]), "s": shaped})
        rows = conn.execute(text("SELECT id, params FROM diagnosis_effects WHERE effect = 'pinion_runout' ORDER BY id"))
        for i, (row_id, params) in enumerate(list(rows)):
            conn.execute(text("UPDATE diagnosis_effects SET params = :p WHERE id = :i"),
                         {"p": json.dumps(json.loads(params) | {"e": 10.0 * (1 + 0.01 * i)}), "i": row_id})
        conn.execute(text("DELETE FROM diagnosis_effects WHERE diagnosis_id IN "
                          "(SELECT id FROM diagnoses WHERE gear_set_serial = :s)"), {"s": undiagnosed})
        conn.execute(text("DELETE FROM diagnoses WHERE gear_set_serial = :s"), {"s": undiagnosed})
    engine.dispose()
    return data, shaped, undiagnosed


@pytest.fixture(scope="module")
def url(edited, tmp_path_factory):
    from rackqc.config import Settings
    from rackqc.dashboard.app import create_app

    from headless import serve_in_thread

    app = create_app(Settings.load(data_dir=edited[0]), cache_dir=tmp_path_factory.mktemp("cache-stored"))
    with serve_in_thread(app) as base:
        yield base


def diagnosis_said(browser, url: str, serial: str) -> str:
    """The Diagnose page's message about ``serial`` once it has its diagnosis."""
    browser.get(f"{url}/diagnose?serial={serial}")
    return wait(browser, lambda d: (t := text_of(d, ids.DG_MESSAGE)) and "concludes missing" in t and t,
                "the diagnosis", timeout=60)


def test_diagnose_shows_the_stored_report_and_its_versions(browser, url, edited):
    from rackqc.pipeline.diagnose.key import RULES_VERSION

    said = diagnosis_said(browser, url, edited[1])
    assert "Read from the night's stored diagnosis" in said
    assert "model version analytical" in said and f"diagnosis rules {RULES_VERSION}" in said
    assert "pinion_runout" in said
    # The stored finding is shown: only the store has it, a recomputation would not.
    findings = text_of(browser, ids.DG_FINDINGS)
    assert ("rack roll: the model's shape is off: the roll follows the prediction with a gain rising 0.5 per "
            "stroke half-length (80 % of the residual)") in findings
    wait(browser, idle, "the refit of the ticked effects")
    assert console_errors(browser) == []


def test_a_gear_set_without_a_stored_diagnosis_is_diagnosed_by_the_page_and_says_so(browser, url, edited):
    said = diagnosis_said(browser, url, edited[2])
    assert "Computed now by this page: the night stored no diagnosis of this gear set." in said
    assert "pinion_runout" in said   # the hidden effect, found by the page's own diagnosis
    wait(browser, idle, "the refit of the ticked effects")


def test_population_warns_of_an_effect_whose_size_does_not_vary_like_its_physics(browser, url):
    browser.get(f"{url}/diagnose")
    # Read on opening: the night's stored diagnoses, no button to press.
    wait(browser, lambda d: "as the night's diagnosis stored them" in text_of(d, ids.DG_POP_STATUS),
         "the stored population", timeout=30)
    assert text_of(browser, ids.DG_POP_WARNINGS) == ""   # by station: no group of 5 gear sets
    browser.find_element("css selector", f"#{ids.DG_POP_BY} input[value='day']").click()
    warning = wait(browser, lambda d: text_of(d, ids.DG_POP_WARNINGS), "the population warning", timeout=30)
    assert "pinion_runout concluded in most gear sets of day" in warning
    assert "with parameters that do not vary like its physics" in warning and "probably a model error" in warning
    assert console_errors(browser) == []


def test_overview_names_the_missing_effects_per_gear_set_and_for_the_night(browser, url, edited):
    browser.get(url + "/")
    cells = wait(browser, lambda d: (c := grid_cells(d, ids.OV_GRID, "missing_effects")) and len(c) > 1 and c,
                 "the missing-effects column", timeout=30)
    assert "pinion_runout" in cells and "— (not diagnosed)" in cells
    names = wait(browser, lambda d: d.execute_script(
        "const h = document.getElementById(arguments[0]); const p = h && h.querySelector('.js-plotly-plot');"
        "return p && p.data && p.data.length ? p.data.map(t => t.name) : null;",
        json.dumps(ids.graph(ids.OV_EFFECTS), sort_keys=True, separators=(",", ":"))), "the night's effects")
    assert names == ["pinion_runout"]
    assert console_errors(browser) == []


def test_the_multibody_roll_is_explained_beside_its_trace(browser, url, edited):
    browser.get(f"{url}/gear-set?serial={edited[1]}")
    wait(browser, lambda d: "PASS" in text_of(d, ids.GS_BADGE) or "FAIL" in text_of(d, ids.GS_BADGE), "the badge")
    wait(browser, idle, "the page's slower parts")
    assert not browser.find_elements("id", ids.GS_ROLL_EXPLANATION)   # no multibody trace, no explanation
    browser.find_element("css selector", f"#{ids.GS_MULTIBODY} input").click()
    note = wait(browser, lambda d: d.find_elements("id", ids.GS_ROLL_EXPLANATION), "the roll explanation",
                timeout=120)[0]
    assert "Why the multibody roll has narrow spikes" in note.text
    assert ROLL_EXPLANATION in note.get_attribute("textContent")   # all six sentences, under the line
    wait(browser, lambda d: any(n.startswith("multibody") for n in trace_names(d, ids.graph(ids.GS_TRACES))),
         "the multibody trace the explanation is about")
    assert console_errors(browser) == []
