"""Models: the stored model versions and their error across the population (the chart where the
error falls as effects are added, read from what the compute stage stored), one gear set's errors per
version, and on request the same ladder recomputed out of sample for a day's gear sets."""

from __future__ import annotations

from datetime import date

import dash
import pandas as pd
from dash import Input, Output, State, callback, dcc, html, no_update

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import gear_set_links, graph_card, message, page_header
from rackqc.dashboard.context import per_store_state, session_cache, store, warmed
from rackqc.domain.channels import CHANNELS, PREDICTED, shown
from rackqc.read import queries
from rackqc.read.gearset import load_selection

dash.register_page(__name__, path="/models", name="Models", title="rackqc · Models", order=3)

#: Gear sets scored for the recomputed ladder at most: each step refits every gear set twice (two folds).
LADDER_LIMIT = 40
#: Short channel name (the ladder's) -> the ``predictions`` table's error column.
ERROR_COLUMNS = {CHANNELS[c].short: CHANNELS[c].rms_column for c in PREDICTED}


def layout(serial: str = "", **_query):
    with store().connect() as conn:
        days = [d.isoformat() for d in queries.test_days(conn)]
    serial = (serial or "").strip()
    return html.Div([
        page_header("Models", "How well each stored model version predicts the bench across the population, "
                              "how the error falls as the effects the diagnosis finds are added, and one gear "
                              "set's error under each version."),
        html.Div(_gear_set(serial) if serial else None, id=ids.MD_GEAR_SET),
        html.H3("Error as effects are added (stored model versions)"),
        html.Div(id=ids.MD_VERSIONS, children=_versions()),
        html.H3("Recomputed out of sample for one day (slow: about a second per gear set)"),
        html.Div([
            html.Div([html.Label("Gear sets tested on"),
                      dcc.Dropdown(id=ids.MD_DAY, options=days, value=days[0] if days else None, clearable=False)],
                     className="control"),
            html.Button("Recompute", id=ids.MD_RUN, className="primary"),
        ], className="controls"),
        html.Div(id=ids.MD_STATUS),
        graph_card(ids.MD_LADDER, figures.empty_figure("press 'Recompute' to score a day's gear sets out of sample"),
                   "Each gear set's rack-drive run: every effect fitted on half the run (interleaved blocks of "
                   "one rack pitch) and scored on the other half; effects in the order the population misses "
                   "them most often. Computed by this page, not stored."),
    ])


def stored_ladder(errors: pd.DataFrame) -> pd.DataFrame:
    """:func:`queries.version_run_errors` as figures.ladder_figure's rows: one per (version, gear set,
    channel); versions in creation order, the baseline (no effect) first."""
    versions = errors.drop_duplicates("version")
    steps = {v: i for i, v in enumerate(versions.sort_values(
        "effects", key=lambda e: e.map(len), kind="stable")["version"])}
    rows = [(steps[r["version"]], r["version"], r["gear_set_serial"], short, r[column])
            for r in errors.to_dict("records") for short, column in ERROR_COLUMNS.items() if pd.notna(r[column])]
    return pd.DataFrame(rows, columns=["step", "model", "gear_set", "channel", "error"])


def _version_errors(state) -> pd.DataFrame:
    """Every prediction aggregated per model version, through ``state`` (context.per_store_state or the warm-up's)."""
    return state("model_version_errors", queries.model_version_errors)


@warmed
def warm_up(over, state) -> None:
    """What the page opens on (context.keep_warm): every prediction aggregated per model version."""
    if not over.missing_tables(("model_versions", "predictions")):
        _version_errors(state)


def _versions():
    if store().missing_tables(("model_versions", "predictions")):
        return message("No model versions are stored in this store yet: the compute stage (`rackqc compute`, "
                       "part of `rackqc nightly`) stores them.", "warning")
    # Every prediction of the store aggregated: once per store content, shared by every session.
    table = _version_errors(per_store_state)
    with store().connect() as conn:
        days = queries.test_days(conn, 1)
        # The latest night's gear sets: a distribution per version, not every run of the year in pandas.
        night = queries.Filters(day_from=days[0], day_to=days[0]) if days else queries.Filters()
        errors = queries.version_run_errors(conn, filters=night)
    if table.empty:
        return message("Model versions exist but none has a prediction yet.", "warning")
    with_effects = (errors["effects"].map(len) > 0).any()
    note = ("Baselines' errors are in sample (one offset per run), versions with effects out of sample "
            "(fitted on one half of each run, scored on the other: docs/models.md), which only favours the baseline."
            if with_effects else
            "Only baselines are stored: `rackqc compute --effects pinion_runout` (for example) stores a version "
            "with effects, scored out of sample, and it appears here.")
    note = f"Gear sets tested on {days[0] if days else '—'} (the latest night). " + note
    return html.Div([
        graph_card(ids.MD_VERSIONS + "-ladder", figures.ladder_figure(stored_ladder(errors), error_name="stored RMS"), note),
        graph_card(ids.MD_VERSIONS + "-chart", figures.versions_figure(table)),
    ])


def _gear_set(serial: str) -> html.Div:
    """One gear set's stored model error under each version, with the links to its other pages."""
    with store().connect() as conn:
        if queries.gear_set(conn, serial) is None:
            return message(f"No gear set '{serial}' in the store.", "error")
        errors = queries.version_run_errors(conn, serials=[serial])
    head = html.Tr([html.Th("model version")] + [html.Th(CHANNELS[c].axis_title().replace("(", "error ("))
                                                  for c in PREDICTED])
    body = []
    for version, part in errors.groupby("version", sort=False):
        cells = []
        for c in PREDICTED:
            values = part[CHANNELS[c].rms_column].dropna()
            cells.append(html.Td(shown(values.iloc[0], CHANNELS[c].resolution) if len(values) else "—"))
        body.append(html.Tr([html.Td(version), *cells]))
    table = html.Table([html.Thead(head), html.Tbody(body)], className="flags") if body else \
        message(f"No stored prediction of gear set {serial} yet.", "warning")
    return html.Div([html.H3(f"Gear set {serial}: stored model error per version (RMS of measured − predicted)"),
                     gear_set_links(serial, "/models"), table], className="card", id=ids.MD_SERIAL)


@callback(Output(ids.graph(ids.MD_LADDER), "figure"), Output(ids.MD_STATUS, "children"),
          Input(ids.MD_RUN, "n_clicks"), State(ids.MD_DAY, "value"), State(ids.SESSION, "data"),
          background=True, progress=[Output(ids.MD_STATUS, "children")], prevent_initial_call=True,
          running=[(Output(ids.MD_RUN, "disabled"), True, False)])
def ladder(set_progress, clicks, day, session):
    from rackqc.read import diagnosis

    if not clicks:
        return no_update, no_update
    if not day:
        return figures.empty_figure("no test day"), message("No bench runs in the store yet.", "warning")

    def compute():
        views, total = load_selection(store(), queries.Filters(day_from=date.fromisoformat(day),
                                                               day_to=date.fromisoformat(day)), LADDER_LIMIT)
        views = [v for v in views if diagnosis.TEST in v.runs]
        reports = []
        for i, view in enumerate(views):
            set_progress(message(f"Diagnosing gear set {i + 1} of {len(views)}…"))
            reports.append(session_cache().get(session, ("diagnosis", view.info["serial"]),
                                               lambda: diagnosis.diagnosis_report(view)))
        order = diagnosis.effect_order(reports)
        errors = diagnosis.ladder(views, order, lambda done, n: set_progress(
            message(f"Scoring out of sample: gear set {done} of {n}…")))
        return errors, order, total

    errors, order, total = session_cache().get(session, ("ladder", day), compute)
    n = errors["gear_set"].nunique() if not errors.empty else 0
    note = (f"{n} gear sets of {day}" + (f" (the latest of {total})" if total > n else "") +
            f"; effects added in order: {', '.join(order) or 'none is missing anywhere'}. Computed by this page.")
    return figures.ladder_figure(errors), message(note, "info")
