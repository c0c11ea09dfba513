"""Statistics: yield by ISO 1328-1 class, the functional checks, and process capability per
CMM characteristic, for a selection of days, batch and bench station."""

from __future__ import annotations

from datetime import date

import dash
import dash_ag_grid as dag
import numpy as np
import pandas as pd
from dash import Input, Output, State, callback, dcc, html

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import graph_card, message, page_header
from rackqc.dashboard.context import per_store_state, session_cache, store, warmed
from rackqc.domain.channels import CMM_CHARACTERISTICS, Quantity, rounded, symbol
from rackqc.read import queries

dash.register_page(__name__, path="/statistics", name="Statistics", title="rackqc · Statistics", order=4)

#: The capability a process must reach (the usual 1.33); a lower Cp or Cpk is highlighted.
CAPABILITY_TARGET = 1.33
_LOW = {"cpk-low": f"params.value !== null && params.value < {CAPABILITY_TARGET}"}
CAPABILITY_COLUMNS = [
    {"field": "characteristic", "headerName": "Characteristic", "minWidth": 190},
    {"field": "unit", "headerName": "Unit"},
    {"field": "n", "headerName": "Values"}, {"field": "mean", "headerName": "Mean deviation"},
    {"field": "std", "headerName": "Std deviation"}, {"field": "lower", "headerName": "Lower tol."},
    {"field": "upper", "headerName": "Upper tol."}, {"field": "cp", "headerName": "Cp", "cellClassRules": _LOW},
    {"field": "cpk", "headerName": f"Cpk (target {CAPABILITY_TARGET})", "cellClassRules": _LOW},
]


def layout(**_query):
    with store().connect() as conn:
        days = queries.test_days(conn)
    # Every batch of the year (7,300 at 2,000 gear sets a night): 0.5 s of SQL, once per store content.
    batches, stations = _batches_and_stations(per_store_state)
    first, last = (days[-1], days[0]) if days else (None, None)
    return html.Div([
        page_header("Statistics", "Quality of a selection of production: how many racks reach each ISO 1328-1 "
                                  "class, how the functional checks come out, and how capable the rack process "
                                  "is per CMM characteristic."),
        html.Div([
            html.Div([html.Label("Test days"),
                      dcc.DatePickerRange(id=ids.ST_DAYS, start_date=first, end_date=last, min_date_allowed=first,
                                          max_date_allowed=last, display_format="YYYY-MM-DD")], className="control"),
            html.Div([html.Label("Rack batch"),
                      dcc.Dropdown(id=ids.ST_BATCH, options=batches, placeholder="all batches")], className="control"),
            html.Div([html.Label("Bench station"),
                      dcc.Dropdown(id=ids.ST_STATION, options=stations, placeholder="all stations")],
                     className="control"),
        ], className="controls"),
        html.Div(id=ids.ST_STATUS),
        html.Div([graph_card(ids.ST_YIELD, figures.empty_figure("grading racks…")),
                  graph_card(ids.ST_CHECKS, figures.empty_figure("judging gear sets…"))], className="row"),
        graph_card(ids.ST_CAPABILITY, figures.empty_figure("")),
        # Six characteristics: every row shown, none hidden in a scrolled box.
        dag.AgGrid(id=ids.ST_CAPABILITY_TABLE, columnDefs=CAPABILITY_COLUMNS, rowData=[],
                   defaultColDef={"resizable": True, "sortable": True, "flex": 1}, style={"height": None},
                   dashGridOptions={"domLayout": "autoHeight"}),
    ])


def _batches_and_stations(state) -> tuple[list[str], list[str]]:
    """Every batch and station of the store, through ``state`` (context.per_store_state or the warm-up's)."""
    return (state(("distinct", "batch"), lambda conn: queries.distinct_values(conn, "batch")),
            state(("distinct", "station"), lambda conn: queries.distinct_values(conn, "station")))


def _moments(state, filters: queries.Filters) -> pd.DataFrame:
    """The capability moments of the selection, through ``state`` (as :func:`_batches_and_stations`)."""
    return state(("capability", filters), lambda conn: queries.capability(conn, filters))


@warmed
def warm_up(over, state) -> None:
    """What the page opens on (context.keep_warm): the batch and station lists, and the capability
    of every test day the date range starts with."""
    _batches_and_stations(state)
    with over.connect() as conn:
        days = queries.test_days(conn)
    if days:
        filters = _filters(days[-1].isoformat(), days[0].isoformat(), None, None)
        _moments(state, filters)


def _filters(start, end, batch, station) -> queries.Filters:
    return queries.Filters(day_from=date.fromisoformat(start[:10]) if start else None,
                           day_to=date.fromisoformat(end[:10]) if end else None, batch=batch or None,
                           station=station or None)


@callback(Output(ids.graph(ids.ST_CAPABILITY), "figure"), Output(ids.ST_CAPABILITY_TABLE, "rowData"),
          Input(ids.ST_DAYS, "start_date"), Input(ids.ST_DAYS, "end_date"), Input(ids.ST_BATCH, "value"),
          Input(ids.ST_STATION, "value"))
def capability(start, end, batch, station):
    # Moments of every CMM value of the selection (1.7 s over 2,000 racks' values on a loaded
    # machine): the same for every visitor until a stage writes.
    filters = _filters(start, end, batch, station)
    moments = _moments(per_store_state, filters)
    table = figures.capability_table(moments)
    return figures.capability_figure(table, CAPABILITY_TARGET), capability_rows(table)


def capability_rows(table: pd.DataFrame) -> list[dict]:
    """The capability table as the grid shows it: plant words, displayed units, deviations at the
    characteristic's resolution, Cp and Cpk to two decimals (infinite for a constant: None)."""
    rows = []
    for r in table.to_dict("records"):
        kind = CMM_CHARACTERISTICS.get(r["kind"]) or Quantity(r["kind"], r["kind"], str(r["unit"]))
        row = {"characteristic": kind.label, "unit": symbol(str(r["unit"])), "n": int(r["n"])}
        row |= {k: rounded(float(r[k]), kind.resolution) for k in ("mean", "std", "lower", "upper")}
        row |= {k: rounded(float(r[k]), 0.01) if np.isfinite(r[k]) else None for k in ("cp", "cpk")}
        rows.append({k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in row.items()})
    return rows


@callback(Output(ids.graph(ids.ST_YIELD), "figure"), Output(ids.graph(ids.ST_CHECKS), "figure"),
          Output(ids.ST_STATUS, "children"),
          Input(ids.ST_DAYS, "start_date"), Input(ids.ST_DAYS, "end_date"), Input(ids.ST_BATCH, "value"),
          Input(ids.ST_STATION, "value"), State(ids.SESSION, "data"))
def quality(start, end, batch, station, session):
    """Stored classes and flags counted in SQL: a plain callback, since a background job's process
    costs more to start (and risks the fork-in-SQLite hang, docs/dashboard.md) than the reads."""
    filters = _filters(start, end, batch, station)

    def compute():
        # Stored by the quality stage (rackqc nightly), counted in SQL over the whole selection.
        with store().connect() as conn:
            return queries.stored_classes(conn, filters), queries.stored_flag_counts(conn, filters)

    classes, counts = session_cache().get(session, ("statistics", filters), compute)
    max_class = min((p.limits.iso1328_grade_max for p in store().products().values()), default=11)
    n_sets = int(counts.groupby("check_name")["n"].sum().max()) if not counts.empty else 0
    note = (f"{len(classes):,} racks graded and {n_sets:,} gear sets judged by the quality stage."
            if len(classes) or n_sets else "No stored classes or flags for this selection: run `rackqc quality` "
                                            "(rackqc nightly runs it).")
    return (figures.yield_figure(classes, max_class),
            figures.flag_totals_figure(counts, "Functional checks of the selection", checks=list(queries.CHECKS)),
            message(note, "info" if len(classes) or n_sets else "warning"))
