"""Gear set: measured against predicted, the rack's CMM per tooth space, and its flags."""

from __future__ import annotations

import json
import math

import dash
from dash import Input, Output, State, callback, clientside_callback, dcc, html, no_update

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import (
    after_drawn,
    flag_limit,
    flag_summary,
    flag_value,
    gear_set_links,
    graph_card,
    message,
    page_header,
    serial_in_url,
    url_sink,
)
from rackqc.dashboard.context import gear_set_view, session_cache, store
from rackqc.domain.channels import CHECKS, BenchTest
from rackqc.physics.multibody.model import ROLL_EXPLANATION
from rackqc.pipeline.quality.flags import CHECK_CHANNEL
from rackqc.read import gearset
from rackqc.read.gearset import MULTIBODY, WITH_EFFECTS, GearSetView, NotInStore

dash.register_page(__name__, path="/gear-set", name="Gear set", title="rackqc · Gear set", order=1)

TESTS = [{"label": " rack drive (both strokes)", "value": BenchTest.RACK_DRIVE.value},
         {"label": f" {BenchTest.PINION_DRIVE.label}", "value": BenchTest.PINION_DRIVE.value}]
#: How a check's limit is drawn on its channel's plot (figures.traces_figure's ``limits``).
LIMIT_KIND = {"yoke_clearance": "pp", "rack_roll": "pp", "rack_force": "band", "pinion_torque": "band"}


def layout(serial: str = "", test: str = "", **_query):
    return html.Div([
        page_header("Gear set", "One gear set's bench test against the models' prediction from its rack's CMM "
                                "report, the residual, its forces against their limits, the CMM per tooth "
                                "space and every quality flag with the value and limit behind it."),
        html.Div([
            html.Div([html.Label("Gear-set serial"),
                      dcc.Input(id=ids.GS_SERIAL, type="text", value=serial or "", debounce=False,
                                placeholder="e.g. GS26-00001", autoComplete="off")], className="control"),
            html.Button("Show", id=ids.GS_GO, className="primary"),
            html.Div([html.Label("Bench test"),
                      dcc.RadioItems(id=ids.GS_TEST, options=TESTS, inline=True,
                                     value=test if test in {t["value"] for t in TESTS} else "rack_drive")],
                     className="control"),
            dcc.Checklist(id=ids.GS_MULTIBODY, options=[{"label": " add the multibody model (a few seconds)",
                                                         "value": MULTIBODY}], value=[]),
        ], className="controls"),
        html.Div(id=ids.GS_MESSAGE),
        html.Div(id=ids.GS_BADGE),
        html.Div(id=ids.GS_LINKS),
        html.Div(id=ids.GS_HEADER),
        url_sink(ids.GS_STATE),
        html.Div(id=ids.GS_MULTIBODY_STATUS),
        dcc.Store(id=ids.GS_STATE),
        dcc.Store(id=ids.GS_DRAWN),
        dcc.Store(id=ids.GS_ZOOM),
        dcc.Store(id=ids.GS_MODELS),
        graph_card(ids.GS_TRACES, figures.empty_figure("choose a gear set"),
                   "Predictions are shifted by one constant per channel: the bench's yoke and roll zeros are "
                   "arbitrary, so a peak-to-peak limit is drawn from each stroke's lowest measured value. Zoom in "
                   "for full resolution (the server sends at most 600 points per trace and stroke)."),
        html.Div(id=ids.GS_ROLL_NOTE),
        html.Div([graph_card(ids.GS_FORCES, figures.empty_figure("")),
                  html.Div([html.H4("Quality flags"), html.Div(id=ids.GS_FLAGS)], className="card")],
                 className="row"),
        graph_card(ids.GS_CMM, figures.empty_figure("")),
    ])


def traces(session, view: GearSetView, test: str, x_range=None):
    run = view.runs.get(test)
    if run is None:
        return figures.empty_figure(f"gear set {view.info['serial']} has no {test.replace('_', ' ')} run")
    key = f"traces:{view.info['serial']}:{test}:{','.join(run.predictions)}"
    frame = session_cache().get(session, ("export", key), lambda: gearset.run_frame(run))
    title = f"{view.info['serial']}, {test.replace('_', ' ')} on {run.station} at {run.started_at:%Y-%m-%d %H:%M}"
    figure = figures.traces_figure(frame, title, x_range=x_range, export=key, test=test, limits=plot_limits(view))
    # Same gear set and test, same view: a zoom survives the traces the slower models add.
    return figure.update_layout(uirevision=f"{view.info['serial']}:{test}")


def forces(view: GearSetView):
    frames = {}
    for channel in ("rack_force", "pinion_torque"):
        for run in view.runs.values():
            if channel in run.data and channel not in frames:
                frames[channel] = gearset.run_frame(run)
    limits = {"rack_force": view.product.limits.rack_force_N, "pinion_torque": view.product.limits.pinion_torque_Nm}
    return figures.forces_figure(frames, limits)


def plot_limits(view: GearSetView) -> dict[str, tuple]:
    """Channel -> the limit its judged check was held against, for figures.traces_figure."""
    out = {}
    for flag in view.judged():
        if flag.check in LIMIT_KIND:
            lo, hi = flag.limit
            out[CHECK_CHANNEL[flag.check]] = ("pp", hi) if LIMIT_KIND[flag.check] == "pp" else ("band", (lo, hi))
    return out


def flags_table(view: GearSetView) -> html.Table:
    predicted = {f.check: f for f in view.judged("predicted")}
    head = html.Tr([html.Th(t) for t in ("check", "measured", "value", "limit", "unit", "why",
                                         "analytical model says")])
    body = []
    for f in view.judged():
        p = predicted.get(f.check)
        check = CHECKS.get(f.check)
        body.append(html.Tr([html.Td(check.label if check else f.check),
                             html.Td(f.status, className=f"status-{f.status}"),
                             html.Td(flag_value(f)), html.Td(flag_limit(f)), html.Td(figures.unit(f.unit)),
                             html.Td(f.reason or "within the limit", title=f.reason or None),
                             html.Td(f"{p.status} ({flag_value(p)})" if p else "—",
                                     className=f"status-{p.status}" if p else "")]))
    return html.Table([html.Thead(head), html.Tbody(body)], className="flags")


def badge(view: GearSetView) -> html.Div:
    """PASS, FAIL or UNKNOWN first, with every check that is not a pass: its value against its limit."""
    status = view.verdict()
    bad = [f for f in view.judged() if f.status != "pass"]
    details = [html.Li(flag_summary(f) + (f": {f.reason}" if f.reason else ""), className=f"status-{f.status}")
               for f in bad]
    if status == "pass":
        words = f"all {len(view.judged())} checks pass"
    else:
        words = f"{len(bad)} check{'s' if len(bad) != 1 else ''} not passed"
    return html.Div([html.Span(status.upper(), className=f"badge badge-{status}", id=ids.GS_VERDICT),
                     html.Span(f"Gear set {view.info['serial']}: {words}.", className="badge-text"),
                     html.Ul(details, className="badge-checks") if details else None],
                    className=f"verdict verdict-{status}")


def header(view: GearSetView) -> html.Div:
    r = view.report
    iso = "unknown" if math.isnan(view.iso_class) else (">11" if view.iso_class >= 12 else f"{view.iso_class:g}")
    batch = r.get("batch") if isinstance(r.get("batch"), str) else "none in the report"
    computed = view.computed()
    text = (f"Rack {view.info['rack_serial']}, pinion {view.info.get('pinion_serial', '—')}, product "
            f"{view.info['product_id']}; CMM report of {r['measured_at']:%Y-%m-%d %H:%M} on "
            f"{r.get('machine') or '—'} (batch {batch}); ISO 1328-1 class {iso}.")
    if computed:
        return message(text + " Not stored by the night's stages, so computed by this page: "
                       + ", ".join(computed) + ".", "warning")
    return message(text + " Predictions, class and flags as the night's stages stored them.", "info")


INPUTS = (Input(ids.GS_GO, "n_clicks"), Input(ids.GS_SERIAL, "n_submit"), Input(ids.GS_TEST, "value"),
          State(ids.GS_SERIAL, "value"), State(ids.SESSION, "data"))


@callback(Output(ids.GS_MESSAGE, "children"), Output(ids.GS_BADGE, "children"), Output(ids.GS_LINKS, "children"),
          Output(ids.GS_HEADER, "children"), Output(ids.graph(ids.GS_TRACES), "figure"),
          Output(ids.GS_STATE, "data"), *INPUTS)
def show(_clicks, _submit, test, serial, session):
    """The verdict and measured against predicted first: what the page is for, as early as possible."""
    serial = (serial or "").strip()
    blank = figures.empty_figure("choose a gear set")
    if not serial:
        return (message("Type a gear-set serial and press Show, or open one from the Overview table.", "info"),
                None, None, None, blank, None)
    try:
        view = gear_set_view(session, serial)
    except NotInStore as exc:
        return message(str(exc), "error"), None, None, None, blank, None
    return (None, badge(view), gear_set_links(serial, "/gear-set"), header(view), traces(session, view, test),
            {"serial": serial, "test": test})


serial_in_url(ids.GS_STATE)
after_drawn(ids.GS_DRAWN, ids.GS_TRACES, State(ids.GS_STATE, "data"))


@callback(Output(ids.graph(ids.GS_FORCES), "figure"), Output(ids.graph(ids.GS_CMM), "figure"),
          Output(ids.GS_FLAGS, "children"), Input(ids.GS_DRAWN, "data"), State(ids.SESSION, "data"))
def details(state, session):
    """Forces, CMM and flags, once the traces are drawn."""
    if not state:
        blank = figures.empty_figure("")
        return blank, blank, None
    view = gear_set_view(session, state["serial"])
    title = f"CMM report of rack {view.info['rack_serial']}: deviation from nominal per tooth space (band: tolerance)"
    return forces(view), figures.cmm_figure(view.cmm, title), flags_table(view)


@callback(Output(ids.GS_MODELS, "data"), Output(ids.GS_MULTIBODY_STATUS, "children"),
          Input(ids.GS_FLAGS, "children"), Input(ids.GS_MULTIBODY, "value"), State(ids.GS_STATE, "data"),
          State(ids.SESSION, "data"), background=True, prevent_initial_call=True,
          running=[(Output(ids.GS_MULTIBODY_STATUS, "children"),
                    message("Fitting the missing effects (and the multibody model, if ticked)…"), None)])
def more_models(_flags, extra, state, session):
    """The slower predictions after the rest of the page: analytical + the effects diagnosis finds
    missing, and the multibody model on request. It only adds them to the session's gear set:
    :func:`redraw` draws them for whatever range the user has zoomed to meanwhile."""
    if not state:
        return no_update, None
    from rackqc.read import diagnosis

    serial = state["serial"]
    view = gear_set_view(session, serial)
    notes = []
    run = view.runs.get(diagnosis.TEST)
    # A model version with effects the compute stage stored is shown as it is: no fit of our own beside it.
    stored_effects = [v for v in (run.predictions if run is not None else ()) if "+" in v and v != WITH_EFFECTS]
    if stored_effects:
        notes.append(f"stored model version{'s' if len(stored_effects) > 1 else ''} with effects: "
                     + ", ".join(stored_effects))
    elif run is not None and WITH_EFFECTS not in run.predictions:
        report, stored = session_cache().get(session, ("diagnosis", serial),
                                             lambda: diagnosis.report_for(store(), view))
        diagnosis.add_effects_prediction(view, report["missing"])
        source = "the night's stored diagnosis" if stored is not None and stored.current else "diagnosed by this page"
        notes.append(f"effects found missing: {', '.join(report['missing']) or 'none'} ({source}; fitted by this "
                     "page: no stored model version has them)")
    if MULTIBODY in (extra or []):
        for run in view.runs.values():
            if MULTIBODY not in run.predictions:
                run.predictions[MULTIBODY] = gearset.align(
                    run.measured(), gearset.multibody(view.product, view.rack, run.kinematics, run.test))
        notes.append("multibody model computed by this page")
    session_cache().put(session, ("view", serial), view)
    models = {"serial": serial, "sources": sorted({s for r in view.runs.values() for s in r.predictions})}
    return models, message("; ".join(notes).capitalize() + ".", "info") if notes else None


@callback(Output(ids.GS_ROLL_NOTE, "children"), Input(ids.GS_MODELS, "data"), Input(ids.GS_STATE, "data"),
          State(ids.SESSION, "data"))
def roll_note(_models, state, session):
    """Why the multibody roll is spiky, beside the trace whenever the multibody prediction is drawn."""
    if not state or state.get("test") != BenchTest.RACK_DRIVE.value:
        return None
    run = gear_set_view(session, state["serial"]).runs.get(state["test"])
    return roll_explanation() if run is not None and MULTIBODY in run.predictions else None


def roll_explanation() -> html.Details:
    """A short line, and the multibody model's own explanation of its roll (ROLL_EXPLANATION) under it."""
    return html.Details([
        html.Summary("Why the multibody roll has narrow spikes: the rack rocks on its few loaded flanks while "
                     "the load passes from one tooth space to the next (physics of the model, not numerics)."),
        html.P(ROLL_EXPLANATION),
        html.P("More in docs/models.md, section \"Roll on production racks\".", className="caption"),
    ], id=ids.GS_ROLL_EXPLANATION, className="card roll-note")


@callback(Output(ids.graph(ids.GS_TRACES), "figure", allow_duplicate=True),
          Output(ids.graph(ids.GS_FORCES), "figure", allow_duplicate=True),
          Input(ids.GS_MODELS, "data"), State(ids.GS_STATE, "data"), State(ids.GS_ZOOM, "data"),
          State(ids.SESSION, "data"), prevent_initial_call=True)
def redraw(models, state, zoom, session):
    """The traces and forces with every model the session's gear set now has, for the current zoom."""
    if not models or not state or models["serial"] != state["serial"]:
        return no_update, no_update
    view = gear_set_view(session, state["serial"])
    return traces(session, view, state["test"], tuple(zoom) if zoom else None), forces(view)


# The x range the plot really shows, read from plotly itself: relayout events also come for a
# resize ("autosize"), and a redraw requested for one would supersede the one for a zoom.
clientside_callback(
    """function(_relayout, shown) {
        const holder = document.getElementById(%s);
        const plot = holder && holder.querySelector('.js-plotly-plot');
        if (!plot || !plot._fullLayout) { return window.dash_clientside.no_update; }
        const axis = plot._fullLayout.xaxis;
        const range = axis.autorange ? null : [axis.range[0], axis.range[1]];
        return JSON.stringify(range) === JSON.stringify(shown) ? window.dash_clientside.no_update : range;
    }""" % json.dumps(json.dumps(ids.graph(ids.GS_TRACES), sort_keys=True, separators=(",", ":"))),
    Output(ids.GS_ZOOM, "data"), Input(ids.graph(ids.GS_TRACES), "relayoutData"), State(ids.GS_ZOOM, "data"),
    prevent_initial_call=True)


@callback(Output(ids.graph(ids.GS_TRACES), "figure", allow_duplicate=True),
          Input(ids.GS_ZOOM, "data"), State(ids.GS_STATE, "data"), State(ids.SESSION, "data"),
          prevent_initial_call=True)
def zoom(x_range, state, session):
    """Redraw the visible range at full resolution (the server-side half of the resampling)."""
    if not state:
        return no_update
    view = gear_set_view(session, state["serial"])
    return traces(session, view, state["test"], tuple(x_range) if x_range else None)
