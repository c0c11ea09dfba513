"""Overview: the night's production at a glance, trends, and every gear set in a searchable table."""

from __future__ import annotations

from datetime import date

import dash
import dash_ag_grid as dag
import pandas as pd
from dash import Input, Output, State, callback, dcc, html, no_update

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import after_drawn, graph_card, message, page_header
from rackqc.dashboard.context import session_cache, store
from rackqc.read import queries

dash.register_page(__name__, path="/", name="Overview", title="rackqc · Overview", order=0)

BLOCK_ROWS = 100
COLUMNS = [
    {"field": "serial", "headerName": "Gear set", "cellRenderer": "markdown", "pinned": "left", "width": 150},
    {"field": "tested_at", "headerName": "Tested at", "width": 170},
    {"field": "station", "headerName": "Station", "width": 100},
    {"field": "batch", "headerName": "Batch", "width": 90},
    {"field": "product", "headerName": "Product", "width": 110},
    {"field": "rack_serial", "headerName": "Rack", "width": 130},
    {"field": "yoke_pp_um", "headerName": "Yoke pp (µm)", "width": 130, "type": "numericColumn"},
    {"field": "roll_pp_deg", "headerName": "Roll pp (deg)", "width": 130, "type": "numericColumn"},
    {"field": "rack_force_max_N", "headerName": "Max |rack force| (N)", "width": 170, "type": "numericColumn"},
    {"field": "pinion_torque_max_Nm", "headerName": "Max pinion torque (N·m)", "width": 190,
     "type": "numericColumn"},
]


def layout(**_query):
    with store().connect() as conn:
        days = queries.test_days(conn)
        totals = queries.counts(conn)
    options = [{"label": d.isoformat(), "value": d.isoformat()} for d in days]
    return html.Div([
        page_header("Overview", "Last night's production: how many gear sets passed, which ones the model "
                                "misses most, trends, and every gear set in the store (click a serial to open it)."),
        html.Div([
            html.Div([html.Label("Night (test day)"),
                      dcc.Dropdown(id=ids.OV_DAY, options=options, value=options[0]["value"] if options else None,
                                   clearable=False)], className="control"),
        ], className="controls"),
        html.Div(_kpi_row(totals), className="kpis"),
        html.Div(id=ids.OV_KPIS, className="kpis"),
        html.Div(id=ids.OV_NIGHT_STATUS),
        dcc.Store(id=ids.OV_DRAWN),
        html.Div([graph_card(ids.OV_FLAGS, figures.empty_figure("judging the night's gear sets…")),
                  graph_card(ids.OV_WORST, figures.empty_figure("comparing measurement and model…"),
                             "Click a bar to open that gear set.")], className="row"),
        html.Div([html.Label("Trend by"),
                  dcc.RadioItems(id=ids.OV_TREND_BY, value="day", inline=True,
                                 options=[{"label": " day", "value": "day"}, {"label": " station", "value": "station"},
                                          {"label": " batch", "value": "batch"}])], className="controls"),
        graph_card(ids.OV_TREND),
        html.H3("All gear sets"),
        html.Div([dcc.Input(id=ids.OV_SEARCH, type="search", placeholder="Search serial, e.g. GS26-00012",
                            debounce=True, autoComplete="off")], className="controls"),
        html.Div(id=ids.OV_SEARCH_MESSAGE),
        dag.AgGrid(id=ids.OV_GRID, columnDefs=COLUMNS, rowModelType="infinite",
                   defaultColDef={"sortable": True, "resizable": True, "filter": False},
                   dashGridOptions={"cacheBlockSize": BLOCK_ROWS, "maxBlocksInCache": 20, "rowHeight": 32,
                                    "animateRows": False},
                   style={"height": "520px"}),
    ])


def _kpi(value, text, kind="") -> html.Div:
    return html.Div([html.Div(value, className="kpi-value"), html.Div(text, className="kpi-label")],
                    className=f"kpi {kind}")


def _kpi_row(totals: dict) -> list:
    return [_kpi(f"{totals['gear_sets']:,}", "gear sets in the store"),
            _kpi(f"{totals['bench_runs']:,}", "bench runs"), _kpi(f"{totals['racks']:,}", "racks measured")]


def _verdicts(summary: pd.DataFrame) -> pd.Series:
    """A gear set fails if any check fails, is unknown if any is unknown, else passes."""
    checks = summary.drop(columns=["serial", "model_error_um"])
    return pd.Series(["fail" if (row == "fail").any() else "unknown" if (row == "unknown").any() else "pass"
                      for _, row in checks.iterrows()], index=summary.index, dtype=object)


@callback(Output(ids.OV_KPIS, "children"), Output(ids.graph(ids.OV_FLAGS), "figure"),
          Output(ids.graph(ids.OV_WORST), "figure"), Output(ids.OV_NIGHT_STATUS, "children"),
          Input(ids.OV_DRAWN, "data"), Input(ids.OV_DAY, "value"), State(ids.SESSION, "data"),
          prevent_initial_call=True,
          running=[(Output(ids.OV_NIGHT_STATUS, "children"),
                    message("Judging the night's gear sets against their limits and the model…"), None)])
def night(_drawn, day, session):
    if not day:
        empty = figures.empty_figure("no bench runs in the store yet")
        return [], empty, empty, message("No bench runs yet: run `rackqc nightly INBOX`.", "warning")

    def compute():
        # The quality stage stored every gear set's flags (rackqc nightly): read, not judged here.
        night = queries.Filters(day_from=date.fromisoformat(day), day_to=date.fromisoformat(day))
        with store().connect() as conn:
            return queries.quality_summary(conn, night)

    summary = session_cache().get(session, ("night", day), compute)
    if summary.empty:
        empty = figures.empty_figure("no stored flags for this night")
        return [], empty, empty, message("Nothing judged for this night yet: run `rackqc quality` "
                                         "(rackqc nightly runs it).", "warning")
    verdicts = _verdicts(summary).value_counts()
    kpis = [_kpi(f"{len(summary):,}", f"gear sets tested on {day}")] + [
        _kpi(f"{int(verdicts.get(s, 0)):,}", s, f"kpi-{s}") for s in figures.STATUSES]
    return (kpis, figures.flag_counts_figure(summary, f"Flags of {day} (per check)"),
            figures.worst_figure(summary), "")


# The night's stored flags are one indexed read (milliseconds), so a plain callback: a background
# job's process is forked from the threaded server, and a fork taken while another request thread
# is inside SQLite inherits its lock and hangs (seen in benchmarks/bench_dashboard.py).
# It starts once the trend is on the screen.
after_drawn(ids.OV_DRAWN, ids.OV_TREND, State(ids.OV_DAY, "value"))


@callback(Output(ids.graph(ids.OV_TREND), "figure"), Input(ids.OV_TREND_BY, "value"))
def trend(by):
    products = store().products()
    limits = {pid: (p.limits.yoke_clearance_max_um, p.limits.roll_pp_max_deg) for pid, p in products.items()}
    with store().connect() as conn:
        frame = queries.trend(conn, by or "day", limits)
    yoke = min((lim[0] for lim in limits.values()), default=None)
    return figures.trend_figure(frame, by or "day", yoke)


@callback(Output(ids.OV_GRID, "filterModel"), Output(ids.OV_SEARCH_MESSAGE, "children"),
          Input(ids.OV_SEARCH, "value"), prevent_initial_call=True)
def search(text):
    text = (text or "").strip()
    if not text:
        return {}, None
    with store().connect() as conn:
        _, total = queries.gear_set_page(conn, queries.Filters(serial_contains=text), 0, 0)
    model = {"serial": {"filterType": "text", "type": "contains", "filter": text}}
    if not queries.is_serial_text(text):
        return model, message(f"'{text}' is not a gear-set serial: serials are letters, digits, '-', '_' and '.' "
                              "(for example GS26-00012).", "error")
    if total == 0:
        return model, message(f"No gear set matches '{text}'. Check the serial on the part's label; "
                              "a part tested tonight appears after the nightly run.", "error")
    return model, message(f"{total:,} gear set{'s' if total != 1 else ''} match '{text}'.", "info")


@callback(Output(ids.OV_GRID, "getRowsResponse"), Input(ids.OV_GRID, "getRowsRequest"))
def rows(request):
    if not request:
        return no_update
    text = ((request.get("filterModel") or {}).get("serial") or {}).get("filter", "")
    sort = [(s["colId"], s["sort"]) for s in request.get("sortModel") or []]
    with store().connect() as conn:
        frame, total = queries.gear_set_page(conn, queries.Filters(serial_contains=text),
                                             request.get("startRow", 0), request.get("endRow", BLOCK_ROWS), sort)
    frame["tested_at"] = frame["tested_at"].map(lambda t: "" if pd.isna(t) else pd.Timestamp(t).isoformat(" "))
    frame["serial"] = [f"[{s}](/gear-set?serial={s})" for s in frame["serial"]]
    for column in ("yoke_pp_um", "roll_pp_deg", "rack_force_max_N", "pinion_torque_max_Nm"):
        frame[column] = frame[column].astype(float).round(4)
    records = frame.astype(object).where(frame.notna(), None).to_dict("records")
    return {"rowData": records, "rowCount": total}


@callback(Output(ids.URL, "href", allow_duplicate=True), Input(ids.graph(ids.OV_WORST), "clickData"),
          prevent_initial_call=True)
def open_worst(click):
    if not click or not click.get("points"):
        return no_update
    return f"/gear-set?serial={click['points'][0]['customdata']}"
