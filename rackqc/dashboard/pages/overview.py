"""Overview: the night's production at a glance, trends, and every gear set in a searchable table."""

from __future__ import annotations

from datetime import date

import dash
import dash_ag_grid as dag
import pandas as pd
from dash import Input, Output, State, callback, clientside_callback, dcc, html, no_update

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import after_drawn, flag_summary, graph_card, message, page_header
from rackqc.dashboard.context import per_store_state, session_cache, store, warmed
from rackqc.domain.channels import CHANNELS, rounded
from rackqc.read import diagnosis, queries  # the diagnosis library (3.5 s) at the server's start, not in a request
from rackqc.read.gearset import stored_flag, verdict

dash.register_page(__name__, path="/", name="Overview", title="rackqc · Overview", order=0)

BLOCK_ROWS = 100
#: Grid column -> (channel, what of it): numbers shown in the channel's unit, at its resolution.
NUMBERS = {"yoke_pp_um": ("yoke_position", "pp"), "roll_pp_deg": ("rack_roll", "pp"),
           "rack_force_max_N": ("rack_force", "max |·|"), "pinion_torque_max_Nm": ("pinion_torque", "max")}
#: What the batch column says when a rack's report names none (ZEISS CALYPSO reports carry no batch).
NO_BATCH = "— (not in the CMM report)"
_VERDICT_STYLE = {"styleConditions": [
    {"condition": f"params.value == '{v}'", "style": {"backgroundColor": c, "color": "white", "fontWeight": "bold"}}
    for v, c in (("FAIL", figures.COLORS["fail"]), ("PASS", figures.COLORS["pass"]),
                 ("UNKNOWN", figures.COLORS["unknown"]))]}


def _number_column(field: str) -> dict:
    channel, what = NUMBERS[field]
    c = CHANNELS[channel]
    return {"field": field, "headerName": f"{c.label} {what} ({c.symbol})", "width": 165, "type": "numericColumn"}


COLUMNS = [
    # The verdict sorts by its rank (fail, unknown, pass, not judged): failures first by default.
    # The table opens failures first (queries.verdict_page); verdict and class are not sortable
    # columns: a sort by them would evaluate them for every gear set of the year.
    {"field": "verdict_rank", "headerName": "Verdict", "width": 110, "pinned": "left", "sortable": False,
     "valueGetter": {"function": "params.data ? params.data.verdict : ''"}, "cellStyle": _VERDICT_STYLE},
    {"field": "serial", "headerName": "Gear set", "cellRenderer": "markdown", "pinned": "left", "width": 150,
     # A text filter on the serial: the search box sets it (filterModel), the server applies it.
     "filter": "agTextColumnFilter", "filterParams": {"filterOptions": ["contains"], "maxNumConditions": 1}},
    {"field": "failing_text", "headerName": "Failing checks (value, limit)", "width": 330, "sortable": False,
     "tooltipField": "failing_reasons"},
    {"field": "iso_class", "headerName": "ISO 1328-1 class", "width": 140, "type": "numericColumn",
     "sortable": False},
    {"field": "missing_effects", "headerName": "Missing effects (night's diagnosis)", "width": 230,
     "sortable": False, "tooltipField": "missing_effects"},
    {"field": "tested_at", "headerName": "Tested at", "width": 170},
    {"field": "station", "headerName": "Station", "width": 100},
    {"field": "batch", "headerName": "Batch", "width": 200, "tooltipField": "batch_note"},
    {"field": "product", "headerName": "Product", "width": 110},
    {"field": "rack_serial", "headerName": "Rack", "width": 130},
    *(_number_column(f) for f in NUMBERS),
]


def layout(serial: str = "", **_query):
    with store().connect() as conn:
        days = queries.test_days(conn)
    # Three COUNT(*) over the year: once per store content, not once per visit.
    totals = _totals(per_store_state)
    serial = (serial or "").strip()
    # The trend and the table's first rows come with the layout (cached per store content and
    # warmed), so the page's first view waits for no callback's round trip; a serial in the
    # address asks the server for its filtered rows instead.
    first_rows = None if serial else _first_rows(per_store_state)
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
        dcc.Store(id=ids.OV_FIRST_ROWS, data=first_rows),
        dcc.Store(id=ids.OV_ROWS_ASKED),
        html.Div([graph_card(ids.OV_FLAGS, _WAITING[ids.OV_FLAGS]),
                  graph_card(ids.OV_WORST, _WAITING[ids.OV_WORST],
                             "Click a bar to open that gear set.")], className="row"),
        graph_card(ids.OV_EFFECTS, _WAITING[ids.OV_EFFECTS],
                   "Against the analytical model, as the night's diagnosis stage stored it; the table's column "
                   "\"Missing effects\" names them per gear set, the Diagnose page explains one."),
        html.Div([html.Label("Trend by"),
                  dcc.RadioItems(id=ids.OV_TREND_BY, value="day", inline=True,
                                 options=[{"label": " day", "value": "day"}, {"label": " station", "value": "station"},
                                          {"label": " batch", "value": "batch"}])], className="controls"),
        graph_card(ids.OV_TREND, _trend_figure(per_store_state, store(), "day")),
        html.H3("All gear sets"),
        html.Div([dcc.Input(id=ids.OV_SEARCH, type="search", placeholder="Search serial, e.g. GS26-00012",
                            debounce=True, autoComplete="off", value=serial or "")], className="controls"),
        html.Div(id=ids.OV_SEARCH_MESSAGE),
        html.P("Failures first, then unknown, then passes, newest serial first (click a header to sort "
               "otherwise). Hover a failing check for the quality stage's full reason.", className="caption"),
        dag.AgGrid(id=ids.OV_GRID, columnDefs=COLUMNS, rowModelType="infinite",
                   defaultColDef={"sortable": True, "resizable": True, "filter": False},
                   dashGridOptions={"cacheBlockSize": BLOCK_ROWS, "maxBlocksInCache": 20, "rowHeight": 32,
                                    "animateRows": False, "tooltipShowDelay": 200,
                                    # Every column in the page (and its text searchable), not only those scrolled to.
                                    "suppressColumnVirtualisation": True},
                   filterModel=_serial_filter(serial) if serial else {},
                   style={"height": "520px"}),
    ])


#: What the night's three plots say until their callbacks answer: built once (a plotly figure
#: costs the layout 10-15 ms each to build).
_WAITING = {name: figures.empty_figure(text).to_plotly_json() for name, text in (
    (ids.OV_FLAGS, "judging the night's gear sets…"), (ids.OV_WORST, "comparing measurement and model…"),
    (ids.OV_EFFECTS, "reading the night's stored diagnoses…"))}


def _kpi(value, text, kind="") -> html.Div:
    return html.Div([html.Div(value, className="kpi-value"), html.Div(text, className="kpi-label")],
                    className=f"kpi {kind}")


def _kpi_row(totals: dict) -> list:
    return [_kpi(f"{totals['gear_sets']:,}", "gear sets in the store"),
            _kpi(f"{totals['bench_runs']:,}", "bench runs"), _kpi(f"{totals['racks']:,}", "racks measured")]


def _verdicts(summary: pd.DataFrame) -> pd.Series:
    """Each gear set's verdict from its stored checks (:func:`rackqc.read.gearset.verdict`)."""
    checks = summary.drop(columns=["serial", "model_error_um"])
    return pd.Series([verdict(s for s in row if isinstance(s, str)) for _, row in checks.iterrows()],
                     index=summary.index, dtype=object)


def _serial_filter(text: str) -> dict:
    return {"serial": {"filterType": "text", "type": "contains", "filter": text}}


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
# It starts once the trend and the table's first rows are on the screen (its three plots cost the
# browser 0.2-0.3 s to draw: drawn before, they delayed the rows).
after_drawn(ids.OV_DRAWN, ids.OV_TREND, State(ids.OV_DAY, "value"), in_layout=True,
            also_shown=f"#{ids.OV_GRID} .ag-cell[col-id='serial'] a")


def trend_limits(over) -> dict[str, tuple[float, float]]:
    """Product id -> (yoke clearance limit µm, roll p-p limit deg), the lines the trend draws."""
    return {pid: (p.limits.yoke_clearance_max_um, p.limits.roll_pp_max_deg) for pid, p in over.products().items()}


def _totals(state) -> dict:
    """Gear sets, runs and racks of the store, through ``state`` (context.per_store_state or the warm-up's)."""
    return state("counts", queries.counts)


def _trend(state, by: str, limits: dict) -> pd.DataFrame:
    """The trend grouped ``by``, through ``state`` (as :func:`_totals`)."""
    return state(("trend", by), lambda c: queries.trend(c, by, limits))


def _first_rows(state) -> dict:
    """The table's first block as it opens (no search, failures first), through ``state`` (as
    :func:`_totals`): {"endRow", "response"}, what the browser answers the grid's first request
    with (:data:`_FIRST_ROWS_OR_ASK`)."""
    return state(("grid", "first block", BLOCK_ROWS),
                 lambda c: {"endRow": BLOCK_ROWS, "response": rows_response(c, "", 0, BLOCK_ROWS, [])})


@warmed
def warm_up(over, state) -> None:
    """What the page opens on (context.keep_warm): the totals, the trend by night and the table's
    first rows."""
    _totals(state)
    _trend_figure(state, over, "day")
    _first_rows(state)


def _trend_figure(state, over, by: str) -> dict:
    """The trend figure grouped ``by`` (day, station, batch) with the products' tightest yoke limit
    of the store ``over``, through ``state`` (as :func:`_totals`), as plotly's JSON: the layout's
    first view and the "Trend by" choice."""
    by = by or "day"

    def draw(_conn) -> dict:
        limits = trend_limits(over)
        # A year of nights, each gear set with its latest runs (0.97 s at 730,000 gear sets):
        # the same for every visitor until a stage writes.
        frame = _trend(state, by, limits)
        yoke = min((lim[0] for lim in limits.values()), default=None)
        return figures.trend_figure(frame, by, yoke).to_plotly_json()

    # The figure, not only its rows, kept: building the two-panel figure costs 0.08 s a visit.
    return state(("trend figure", by), draw)


@callback(Output(ids.graph(ids.OV_TREND), "figure"), Input(ids.OV_TREND_BY, "value"), prevent_initial_call=True)
def trend(by):
    # The layout draws the trend by day; this answers a change of "Trend by".
    return _trend_figure(per_store_state, store(), by)


@callback(Output(ids.OV_GRID, "filterModel"), Output(ids.OV_SEARCH_MESSAGE, "children"),
          Input(ids.OV_SEARCH, "value"), prevent_initial_call=True)
def search(text):
    text = (text or "").strip()
    if not text:
        return {}, None
    with store().connect() as conn:
        _, total = queries.gear_set_page(conn, queries.Filters(serial_contains=text), 0, 0)
    model = _serial_filter(text)
    if not queries.is_serial_text(text):
        return model, message(f"'{text}' is not a gear-set serial: serials are letters, digits, '-', '_' and '.' "
                              "(for example GS26-00012).", "error")
    if total == 0:
        return model, message(f"No gear set matches '{text}'. Check the serial on the part's label; "
                              "a part tested tonight appears after the nightly run.", "error")
    return model, message(f"{total:,} gear set{'s' if total != 1 else ''} match '{text}'.", "info")


#: The grid's request for a block of rows, answered in the browser: the first block as the page
#: opens (no search, no sort) from the layout, once (the layout's store is emptied, so a later
#: request of the same block, e.g. after a search is cleared, goes to the server and reads the
#: database as it is then); any other block is handed to the server (:func:`rows`). The time
#: asked makes two equal requests two changes of the server's input.
_FIRST_ROWS_OR_ASK = """function(request, first) {
    const skip = window.dash_clientside.no_update;
    if (!request) { return [skip, skip, skip]; }
    const plain = first && request.startRow === 0 && request.endRow === first.endRow
        && !Object.keys(request.filterModel || {}).length && !(request.sortModel || []).length;
    if (plain) { return [first.response, null, skip]; }
    return [skip, skip, {startRow: request.startRow, endRow: request.endRow, filterModel: request.filterModel,
                         sortModel: request.sortModel, asked_at_ms: Date.now()}];
}"""
clientside_callback(_FIRST_ROWS_OR_ASK, Output(ids.OV_GRID, "getRowsResponse", allow_duplicate=True),
                    Output(ids.OV_FIRST_ROWS, "data"), Output(ids.OV_ROWS_ASKED, "data"),
                    Input(ids.OV_GRID, "getRowsRequest"), State(ids.OV_FIRST_ROWS, "data"),
                    prevent_initial_call=True)


@callback(Output(ids.OV_GRID, "getRowsResponse", allow_duplicate=True), Input(ids.OV_ROWS_ASKED, "data"),
          prevent_initial_call=True)
def rows(request):
    if not request:
        return no_update
    text = ((request.get("filterModel") or {}).get("serial") or {}).get("filter", "")
    sort = [(s["colId"], s["sort"]) for s in request.get("sortModel") or []]
    with store().connect() as conn:
        return rows_response(conn, text, request.get("startRow", 0), request.get("endRow", BLOCK_ROWS), sort)


def rows_response(conn, serial_contains: str, start: int, end: int, sort: list[tuple[str, str]]) -> dict:
    """The grid's rows ``start`` to ``end`` whose serial contains ``serial_contains`` (failures first,
    or by ``sort``: [(column, "asc"|"desc")]), with each one's missing effects, and how many match:
    AG Grid's getRowsResponse."""
    frame, total = queries.verdict_page(conn, queries.Filters(serial_contains=serial_contains), start, end, sort)
    missing = queries.missing_effects(conn, frame["serial"].tolist())
    frame["missing_effects"] = [missing_effects_words(missing.get(s)) for s in frame["serial"]]
    return {"rowData": grid_rows(frame), "rowCount": total}


def missing_effects_words(effects: list[str] | None) -> str:
    """A gear set's stored diagnosis in the table: the effects it concluded missing, or why none."""
    if effects is None:
        return "— (not diagnosed)"
    return ", ".join(effects) if effects else "none"



@callback(Output(ids.graph(ids.OV_EFFECTS), "figure"), Input(ids.OV_DRAWN, "data"), Input(ids.OV_DAY, "value"),
          prevent_initial_call=True)
def night_effects(_drawn, day):
    """The night's prevalence of each missing effect, read from the stored diagnoses (an indexed read
    of the night's rows: nothing is diagnosed here)."""
    if not day:
        return figures.empty_figure("no bench runs in the store yet")
    night = queries.Filters(day_from=date.fromisoformat(day), day_to=date.fromisoformat(day))
    with store().connect() as conn:
        groups = diagnosis.stored_population(conn, night, None)
    if not groups:
        return figures.empty_figure("the night stored no diagnosis (rackqc nightly diagnoses every gear set)")
    return figures.population_figure([g | {"group": day} for g in groups], "night",
                                     title=f"Effects the model misses on {day} (stored diagnoses)")


def grid_rows(frame: pd.DataFrame) -> list[dict]:
    """:func:`queries.verdict_page`'s rows as the grid shows them: verdict in capitals, failing checks
    in words with value and limit (the full reasons for the tooltip), numbers at their channel's
    resolution, a blank batch said why."""
    frame = frame.copy()
    frame["tested_at"] = frame["tested_at"].map(lambda t: "" if pd.isna(t) else f"{pd.Timestamp(t):%Y-%m-%d %H:%M}")
    frame["serial"] = [f"[{s}](/gear-set?serial={s})" for s in frame["serial"]]
    frame["verdict"] = [v.upper() if v != queries.NOT_JUDGED else v for v in frame["verdict"]]
    flags = [[stored_flag(f) for f in failing] for failing in frame["failing"]]
    frame["failing_text"] = ["; ".join(flag_summary(f) for f in fs) for fs in flags]
    frame["failing_reasons"] = ["\n".join(f"{flag_summary(f)}: {f.reason}" for f in fs) or None for fs in flags]
    frame["iso_class"] = [None if pd.isna(c) else (">11" if c >= 12 else int(c)) for c in frame["iso_class"]]
    no_batch = frame["batch"].isna()
    frame["batch_note"] = [("The rack's CMM report names no batch (ZEISS CALYPSO reports carry none)."
                            if missing else None) for missing in no_batch]
    frame["batch"] = frame["batch"].where(~no_batch, NO_BATCH)
    for column, (channel, _) in NUMBERS.items():
        frame[column] = [rounded(v, CHANNELS[channel].resolution) for v in frame[column].astype(float)]
    frame = frame.drop(columns=["failing"])
    return frame.astype(object).where(frame.notna(), None).to_dict("records")


@callback(Output(ids.URL, "href", allow_duplicate=True), Input(ids.graph(ids.OV_WORST), "clickData"),
          prevent_initial_call=True)
def open_worst(click):
    if not click or not click.get("points"):
        return no_update
    return f"/gear-set?serial={click['points'][0]['customdata']}"
