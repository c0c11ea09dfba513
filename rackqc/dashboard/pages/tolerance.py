"""Tolerance: which ISO 1328-1 rack class the product's functional limits need (issue 19, seed §8).

The Monte Carlo of :mod:`rackqc.design.tolerance` on the store's plant, run in a background
callback: yield against class with its interval and the target line, the plant's own yield
beside the stored one, the share of the failures each characteristic drives, and the what-if
of one characteristic at a class with last month's gear sets a CMM limit would have stopped.
Ids and figures live here: one file, its callbacks, its pure figure functions.
"""

from __future__ import annotations

import dash
import plotly.graph_objects as go
from dash import Input, Output, State, callback, dcc, html

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import graph_card, message, page_header
from rackqc.dashboard.context import session_cache, store

dash.register_page(__name__, path="/tolerance", name="Tolerance", title="rackqc · Tolerance", order=5)

# --- ids -------------------------------------------------------------------------------------
PRODUCT = "tolerance-product"
TARGET = "tolerance-target"
SAMPLES = "tolerance-samples"
WHAT_IF = "tolerance-what-if"
WHAT_IF_CLASS = "tolerance-what-if-class"
RUN = "tolerance-run"
STATUS = "tolerance-status"
YIELD = "tolerance-yield"
SHARES = "tolerance-shares"
WHAT_IF_TEXT = "tolerance-what-if-text"

SAMPLE_CHOICES = (1000, 2000, 5000, 20000)
DEFAULT_SAMPLES = 1000
CHARACTERISTICS = {"helix": "helix slope fHβ", "profile": "profile slope fHα", "pitch": "pitch fp, Fp"}


def layout(**_query):
    products = sorted(store().products()) if not store().missing_tables() else []
    return html.Div([
        page_header("Tolerance", "Which rack accuracy the customer's functional limits need: the predicted yield "
                                 "of racks made to each ISO 1328-1 class and as the plant makes them, and which "
                                 "characteristic drives the failures (docs/tolerance.md)."),
        html.Div([
            html.Div([html.Label("Product"),
                      dcc.Dropdown(id=PRODUCT, options=products, value=products[0] if products else None,
                                   clearable=False)], className="control"),
            html.Div([html.Label("Target yield"),
                      dcc.Input(id=TARGET, type="number", value=0.99, min=0.5, max=1.0, step=0.005)],
                     className="control"),
            html.Div([html.Label("Racks per class"),
                      dcc.Dropdown(id=SAMPLES, options=list(SAMPLE_CHOICES), value=DEFAULT_SAMPLES,
                                   clearable=False)], className="control"),
            html.Div([html.Label("What-if: characteristic"),
                      dcc.Dropdown(id=WHAT_IF, options=[{"label": v, "value": k} for k, v in CHARACTERISTICS.items()],
                                   value="helix", clearable=False)], className="control"),
            html.Div([html.Label("at class"),
                      dcc.RadioItems(id=WHAT_IF_CLASS, options=list(range(4, 12)), value=6, inline=True)],
                     className="control"),
            html.Button("Run", id=RUN, className="primary"),
        ], className="controls"),
        html.Div(id=STATUS),
        html.Div([graph_card(YIELD, figures.empty_figure("running the Monte Carlo…"),
                             "Share of racks whose four functional checks pass, with its 95 % Monte Carlo "
                             "interval; the plant's own scatter as a band, the stored yield as a line."),
                  graph_card(SHARES, figures.empty_figure(""),
                             "Of the plant's predicted failures, the share that would pass if one "
                             "characteristic were made to the drawing, the rest as the plant makes them.")],
                 className="row"),
        html.Div(id=WHAT_IF_TEXT),
    ])


# --- figures (pure functions of the report) --------------------------------------------------

def yield_figure(report: dict) -> go.Figure:
    """Yield (%) against ISO 1328-1 class with the interval, the target line and the plant's yield."""
    classes = report["classes"]
    x = [c["class"] for c in classes]
    y = [100 * (c["yield"] or 0.0) for c in classes]
    lo = [100 * (c["interval"][0] or 0.0) for c in classes]
    hi = [100 * (c["interval"][1] or 0.0) for c in classes]
    fig = go.Figure(go.Scatter(x=x, y=y, mode="lines+markers", name="racks of the class",
                               error_y={"type": "data", "symmetric": False, "array": [h - v for h, v in zip(hi, y)],
                                        "arrayminus": [v - low for v, low in zip(y, lo)]}))
    plant = report["plant"]
    if plant["yield"] is not None:
        p_lo, p_hi = (100 * v for v in plant["interval"])
        fig.add_hrect(y0=p_lo, y1=p_hi, fillcolor="orange", opacity=0.25, line_width=0,
                      annotation_text=f"plant's scatter {100 * plant['yield']:.1f} %", annotation_position="top left")
    stored = plant["stored"]
    if stored.get("yield") is not None:
        fig.add_hline(y=100 * stored["yield"], line_dash="dot", line_color="orange",
                      annotation_text=f"stored, {stored['judged']} gear sets", annotation_position="bottom left")
    fig.add_hline(y=100 * report["target"], line_dash="dash", line_color="green",
                  annotation_text=f"target {100 * report['target']:.1f} %", annotation_position="bottom right")
    loosest = report["loosest_class"]
    fig.update_layout(title=f"{report['product']}: loosest class reaching the target: "
                            f"{loosest if loosest else 'none'}",
                      xaxis_title="ISO 1328-1 flank tolerance class", yaxis_title="predicted yield (%)",
                      yaxis_range=[0, 101], margin={"t": 50})
    return fig


def shares_figure(report: dict) -> go.Figure:
    """Horizontal bars: share of the plant's failures each characteristic (or its trend) drives, %."""
    shares = report["plant"].get("failure_shares") or {}
    rows = sorted(((report["groups"][g], 100 * v) for g, v in shares.items()), key=lambda r: r[1])
    fig = go.Figure(go.Bar(x=[v for _, v in rows], y=[w for w, _ in rows], orientation="h", name="share"))
    fig.update_layout(title="What the plant's failures come from", xaxis_title="failures removed (%)",
                      xaxis_range=[0, 100], margin={"l": 220, "t": 50})
    return fig


def what_if_text(report: dict) -> html.Div:
    w = report.get("what_if")
    if not w:
        return html.Div()
    month = w["last_month"]
    lo, hi = w["interval"]
    return message(f"{w['label']}: predicted yield {100 * w['yield']:.1f} % ({100 * lo:.1f} … {100 * hi:.1f} %), "
                   f"against {100 * report['plant']['yield']:.1f} % as the plant makes it. Of the "
                   f"{month['gear_sets']} gear sets tested {month['from']} … {month['to']}, "
                   f"{month['stopped_at_cmm']} would have been stopped at the CMM: "
                   f"{month['scrapped_at_cmm_instead_of_bench']} of them failed at the bench (scrapped at the CMM "
                   f"instead), {month['stopped_but_passed_bench']} passed it.", "info")


# --- the callback ----------------------------------------------------------------------------

@callback(Output(ids.graph(YIELD), "figure"), Output(ids.graph(SHARES), "figure"), Output(WHAT_IF_TEXT, "children"),
          Output(STATUS, "children"),
          Input(RUN, "n_clicks"), Input(PRODUCT, "value"), State(TARGET, "value"), State(SAMPLES, "value"),
          State(WHAT_IF, "value"), State(WHAT_IF_CLASS, "value"), State(ids.SESSION, "data"),
          background=True, running=[(Output(RUN, "disabled"), True, False),
                                    (Output(STATUS, "children"), message("Running the Monte Carlo…"), None)])
def run(_clicks, product, target, samples, characteristic, flank_class, session):
    from rackqc.design.plant import NoPlantData, load_plant
    from rackqc.design.tolerance import tolerance_report

    empty = figures.empty_figure("no result")
    if not product:
        return empty, empty, html.Div(), message("No product in the store yet: run `rackqc nightly INBOX`.",
                                                 "warning")
    target = 0.99 if target is None else min(max(float(target), 0.0), 1.0)
    key = ("tolerance", product, target, int(samples), characteristic, int(flank_class))

    def compute():
        with store().connect() as conn:
            plant = load_plant(conn, product)
        return tolerance_report(plant, int(samples), 1, target, what_if=(characteristic, int(flank_class)))

    try:
        report = session_cache().get(session, key, compute)
    except (NoPlantData, ValueError) as exc:
        return empty, empty, html.Div(), message(str(exc), "warning")
    stored, check = report["plant"]["stored"], report["plant"]["check"]
    note = (f"{report['samples']} racks per class, seed {report['seed']}; the plant makes "
            + ", ".join(f"{k.replace('_', ' ')} class {v if v <= 11 else '>11'}"
                        for k, v in report["scatter"]["classes"].items()) + ".")
    if stored.get("judged"):
        lo, hi = check["interval"]
        note += (f" Stored yield {100 * stored['yield']:.1f} % of {stored['judged']} gear sets, predicted for that "
                 f"many {100 * lo:.1f} … {100 * hi:.1f} %: {'agrees' if check['agrees'] else 'does not agree'}.")
    return yield_figure(report), shares_figure(report), what_if_text(report), message(note, "info")
