"""Diagnose: where the model fails for a gear set, which effect is missing; switch effects on and
watch the out-of-sample error fall. And which effects a population misses."""

from __future__ import annotations

from datetime import date

import dash
import dash_ag_grid as dag
from dash import Input, Output, State, callback, dcc, html, no_update

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import gear_set_links, graph_card, message, page_header, serial_in_url, url_sink
from rackqc.dashboard.context import gear_set_view, session_cache, store
from rackqc.domain.channels import BY_SHORT, BenchTest, finding_words
from rackqc.domain.channels import CHANNELS as BENCH_CHANNELS
from rackqc.read import diagnosis, queries
from rackqc.read.gearset import NotInStore, load_selection

dash.register_page(__name__, path="/diagnose", name="Diagnose", title="rackqc · Diagnose", order=2)

CHANNELS = [{"label": f" {BENCH_CHANNELS[c].label}", "value": c}
            for c in ("yoke_position", "rack_roll", "rack_force")]
CANDIDATE_COLUMNS = [
    {"field": "effect", "headerName": "Effect", "width": 150},
    {"field": "missing", "headerName": "Missing?", "width": 100, "tooltipField": "why"},
    {"field": "why", "headerName": "Why (the selection's rule)", "width": 330, "tooltipField": "why"},
    {"field": "explained_pct", "headerName": "Would explain (% of structure)", "width": 200},
    {"field": "delta_bic", "headerName": "ΔBIC", "width": 90},
    {"field": "channels", "headerName": "Channels", "width": 110},
    {"field": "plausible", "headerName": "Plausible", "width": 200, "tooltipField": "plausible"},
    {"field": "parameters", "headerName": "Fitted parameters", "flex": 1, "minWidth": 300,
     "tooltipField": "parameters"},
]
#: Gear sets diagnosed for a population at most, when the page computes it (about a third of a second each).
POPULATION_LIMIT = 60
#: What the population may be grouped by (rackqc.read.diagnosis.GROUP_COLUMNS).
POPULATION_GROUPS = ("station", "batch", "day", "pinion lot")


def _effect_names() -> list[str]:
    from rackqc.effects.registry import available_effects

    return sorted(available_effects())


def layout(serial: str = "", **_query):
    with store().connect() as conn:
        days = [d.isoformat() for d in queries.test_days(conn)]
    return html.Div([
        page_header("Diagnose", "Where the model misses the measurement of one gear set, which known physical "
                                "effect explains it, and what happens to the prediction error when you switch "
                                "that effect on."),
        html.Div([
            html.Div([html.Label("Gear-set serial"),
                      dcc.Input(id=ids.DG_SERIAL, type="text", value=serial or "", placeholder="e.g. GS26-00001",
                                autoComplete="off")], className="control"),
            html.Button("Diagnose", id=ids.DG_GO, className="primary"),
            html.Div([html.Label("Channel shown"),
                      dcc.RadioItems(id=ids.DG_CHANNEL, options=CHANNELS, value="yoke_position", inline=True)],
                     className="control"),
        ], className="controls"),
        html.Div(id=ids.DG_MESSAGE),
        html.Div(id=ids.DG_LINKS),
        html.Div(id=ids.DG_FINDINGS),
        dcc.Store(id=ids.DG_STATE),
        url_sink(ids.DG_STATE),
        html.Div([
            html.H4("Candidate effects, ranked (from the rack-drive run)"),
            # Every candidate visible (a dozen rows at most): no rows hidden in a scrolled box.
            dag.AgGrid(id=ids.DG_CANDIDATES, columnDefs=CANDIDATE_COLUMNS, rowData=[],
                       defaultColDef={"resizable": True, "sortable": True}, style={"height": None},
                       dashGridOptions={"domLayout": "autoHeight", "tooltipShowDelay": 200,
                                        "suppressColumnVirtualisation": True}),
            html.H4("Switch effects on or off (the ones the diagnosis concluded missing start ticked)"),
            dcc.Checklist(id=ids.DG_SWITCHES, options=[{"label": f" {n}", "value": n} for n in _effect_names()],
                          value=[], inline=True, className="switches"),
            html.Div(id=ids.DG_ERROR_TEXT, className="error-text"),
        ], className="card"),
        graph_card(ids.DG_ERROR, figures.empty_figure("diagnose a gear set first")),
        html.Div([graph_card(ids.DG_ANGLE, figures.empty_figure("")),
                  graph_card(ids.DG_SPECTRUM, figures.empty_figure(""))], className="row"),
        html.H3("Population"),
        html.Div([
            html.Div([html.Label("Test day"),
                      dcc.Dropdown(id=ids.DG_POP_DAY, options=days, value=days[0] if days else None,
                                   clearable=False)], className="control"),
            html.Div([html.Label("Group by"),
                      dcc.RadioItems(id=ids.DG_POP_BY, value="station", inline=True,
                                     options=[{"label": f" {b}", "value": b} for b in POPULATION_GROUPS])],
                     className="control"),
            html.Button("Diagnose the population again here", id=ids.DG_POP_RUN),
        ], className="controls"),
        html.Div(id=ids.DG_POP_STATUS),
        html.Div(id=ids.DG_POP_WARNINGS),
        graph_card(ids.DG_POPULATION, figures.empty_figure("reading the night's stored diagnoses…")),
    ])


@callback(Output(ids.DG_MESSAGE, "children"), Output(ids.DG_LINKS, "children"),
          Output(ids.DG_CANDIDATES, "rowData"), Output(ids.DG_SWITCHES, "value"), Output(ids.DG_FINDINGS, "children"),
          Output(ids.DG_STATE, "data"),
          Input(ids.DG_GO, "n_clicks"), Input(ids.DG_SERIAL, "n_submit"), State(ids.DG_SERIAL, "value"),
          State(ids.SESSION, "data"))
def run_diagnosis(_clicks, _submit, serial, session):
    """The gear set's diagnosis in a plain callback: the night's stored report when it is the one of
    the gear set's current inputs (an indexed read), else computed here (about 0.3 s) and said so.
    A typo is answered at once. No background job: nothing is forked from the threaded server."""
    serial = (serial or "").strip()
    if not serial:
        return message("Type a gear-set serial and press Diagnose.", "info"), None, [], [], None, None
    try:
        view = gear_set_view(session, serial)
    except NotInStore as exc:
        return message(str(exc), "error"), None, [], [], None, None
    links = gear_set_links(serial, "/diagnose")
    if diagnosis.TEST not in view.runs:
        return message(f"Gear set {serial} has no rack-drive run to diagnose.", "error"), links, [], [], None, None
    report, stored = session_cache().get(session, ("diagnosis", serial),
                                         lambda: diagnosis.report_for(store(), view))
    missing = ", ".join(report["missing"]) or "none of the known effects"
    text = (f"Gear set {serial}: the diagnosis concludes missing: {missing}. {source_words(stored)} "
            "Those effects are switched on below; untick or tick effects to refit (computed by this page) "
            "and see the out-of-sample error before and after.")
    rows = diagnosis.candidates_table(report).to_dict("records")
    ticked = [e for e in report["missing"] if e in _effect_names()]
    return (message(text, "info"), links, rows, ticked, findings(report.get("unexplained", [])),
            {"serial": serial})


def source_words(stored) -> str:
    """Where the page's diagnosis came from, in a sentence (stored and current, stale, or none)."""
    if stored is not None and stored.current and stored.report is not None:
        return f"Read from the night's stored diagnosis ({stored.provenance()})."
    if stored is None:
        return "Computed now by this page: the night stored no diagnosis of this gear set."
    if stored.report is None:
        return f"Computed now by this page: the stored diagnosis is an error ({stored.error})."
    return f"Computed now by this page: the stored diagnosis is not current ({stored.stale})."


def findings(unexplained: list[dict]) -> html.Div | None:
    """What no candidate effect explains, each in the plant's words for its domain (model form, scatter
    between tooth spaces, coloured noise, ...), then the diagnosis's own description."""
    if not unexplained:
        return None
    items = [html.Li([html.B(f"{BY_SHORT[u['channel']].label}: {finding_words(u.get('domain'))}"),
                      f": {u['description']}",
                      f" ({100 * u['fraction_of_residual']:.0f} % of the residual)"
                      if u.get("fraction_of_residual") is not None else ""],
                     className=f"finding finding-{u.get('domain') or 'unnamed'}")
             for u in unexplained]
    return html.Div([html.H4("Not explained by any known effect"), html.Ul(items)], className="card findings")


serial_in_url(ids.DG_STATE)


@callback(Output(ids.graph(ids.DG_ERROR), "figure"), Output(ids.graph(ids.DG_ANGLE), "figure"),
          Output(ids.graph(ids.DG_SPECTRUM), "figure"), Output(ids.DG_ERROR_TEXT, "children"),
          Input(ids.DG_STATE, "data"), Input(ids.DG_SWITCHES, "value"), Input(ids.DG_CHANNEL, "value"),
          State(ids.SESSION, "data"), background=True, prevent_initial_call=True,
          running=[(Output(ids.DG_ERROR_TEXT, "children"), "Refitting…", None)])
def switch_effects(state, effects, channel, session):
    if not state:
        return no_update, no_update, no_update, ""
    serial, effects = state["serial"], sorted(effects or [])
    view = gear_set_view(session, serial)
    switched = session_cache().get(session, ("switch", serial, tuple(effects)),
                                   lambda: diagnosis.switch(view, effects))
    if channel not in switched.rows:
        blank = figures.empty_figure(f"the rack-drive run has no {figures.word(channel)}")
        return figures.error_figure(switched.oos_before, switched.oos_after, switched.effects), blank, blank, ""
    domain = diagnosis.angle_domain(view, switched, channel)
    short = diagnosis.SHORT[channel]
    before, after = switched.oos_before[short], switched.oos_after[short]
    unit, name = figures.unit(channel), figures.word(channel)
    if switched.effects:
        change = 100 * (after - before) / before if before else 0.0
        text = (f"Out-of-sample {name} error: {before:.3g} {unit} without effects → "
                f"{after:.3g} {unit} with {', '.join(switched.effects)} ({change:+.0f} %).")
    else:
        text = f"Out-of-sample {name} error of the baseline model: {before:.3g} {unit}."
    return (figures.error_figure(switched.oos_before, switched.oos_after if switched.effects else None,
                                 switched.effects),
            figures.angle_figure(domain["angle"], domain["before"], domain["after"], domain["averages"], channel),
            figures.spectrum_figure(domain["spectra"], channel), text)


@callback(Output(ids.graph(ids.DG_POPULATION), "figure"), Output(ids.DG_POP_STATUS, "children"),
          Output(ids.DG_POP_WARNINGS, "children"), Input(ids.DG_POP_DAY, "value"), Input(ids.DG_POP_BY, "value"))
def stored_population(day, by):
    """The day's population as the night's diagnosis stage stored it: counted from ``diagnoses`` and
    ``diagnosis_effects`` (a plain callback, one indexed read of the night), with the warnings of
    effects concluded as a model error would be."""
    if not day:
        return figures.empty_figure("no test day"), message("No bench runs in the store yet.", "warning"), None
    night = queries.Filters(day_from=date.fromisoformat(day), day_to=date.fromisoformat(day))
    with store().connect() as conn:
        groups = diagnosis.stored_population(conn, night, by)
    if not groups:
        return (figures.empty_figure("no stored diagnosis for this day"),
                message(f"The night stored no diagnosis of {day} (rackqc nightly diagnoses every gear set): press "
                        f"'Diagnose the population again here' to diagnose up to {POPULATION_LIMIT} of its gear "
                        "sets on this page.", "warning"), None)
    n = sum(g["n_sets"] for g in groups)
    note = f"{n:,} gear sets of {day}, as the night's diagnosis stored them (against the analytical model)."
    return figures.population_figure(groups, by), message(note, "info"), population_warnings(groups, by)


def population_warnings(groups: list[dict], by: str) -> html.Div | None:
    """The population's warnings, one line each, in words: effects concluded in most gear sets of a
    group with parameters that do not vary as their physics would (``probable_model_error``), and a
    gain of the baseline the group's runs show together (``model_gain``;
    rackqc.pipeline.diagnose.population)."""
    lines = [html.Li([html.B(head), rest], className="population-warning", title=w["description"])
             for g in groups for w in g.get("warnings", []) for head, rest in [diagnosis.warning_words(w, g, by)]]
    return html.Div([html.H4("Probable model errors"), html.Ul(lines)],
                    className="message message-warning") if lines else None


@callback(Output(ids.graph(ids.DG_POPULATION), "figure", allow_duplicate=True),
          Output(ids.DG_POP_STATUS, "children", allow_duplicate=True),
          Output(ids.DG_POP_WARNINGS, "children", allow_duplicate=True),
          Input(ids.DG_POP_RUN, "n_clicks"), State(ids.DG_POP_DAY, "value"), State(ids.DG_POP_BY, "value"),
          State(ids.SESSION, "data"), background=True, prevent_initial_call=True,
          progress=[Output(ids.DG_POP_STATUS, "children")],
          running=[(Output(ids.DG_POP_RUN, "disabled"), True, False)])
def population(set_progress, _clicks, day, by, session):
    """The day's gear sets diagnosed again by this page (up to :data:`POPULATION_LIMIT`), on request."""
    if not day:
        return figures.empty_figure("no test day"), message("No bench runs in the store yet.", "warning"), None

    def compute():
        views, total = load_selection(store(), queries.Filters(day_from=date.fromisoformat(day),
                                                               day_to=date.fromisoformat(day)), POPULATION_LIMIT)
        reports = []
        for i, view in enumerate(v for v in views if diagnosis.TEST in v.runs):
            set_progress(message(f"Diagnosing gear set {i + 1} of {len(views)}…"))
            reports.append(diagnosis.diagnosis_report(view) | {"group": _group_of(view, by)})
        return reports, total

    reports, total = session_cache().get(session, ("population", day, by), compute)
    groups = diagnosis.population(reports, "group")
    note = f"{len(reports)} gear sets of {day} diagnosed now by this page" + (
        f" (the latest of {total})" if total > len(reports) else "") + "."
    return figures.population_figure(groups, by), message(note, "info"), population_warnings(groups, by)


def _group_of(view, by: str) -> str:
    """A gear set's group for a population this page diagnoses (the stored one groups in SQL)."""
    run = view.runs[BenchTest.RACK_DRIVE]
    value = {"station": run.station, "batch": view.report.get("batch"), "day": f"{run.started_at:%Y-%m-%d}",
             "pinion lot": None}[by]
    return value if isinstance(value, str) else "(none)"
