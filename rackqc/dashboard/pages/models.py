"""Models: the model versions and their error across the population, and the chart where the
error falls as effects are added."""

from __future__ import annotations

from datetime import date

import dash
from dash import Input, Output, State, callback, ctx, dcc, html

from rackqc.dashboard import figures, ids
from rackqc.dashboard.components import graph_card, message, page_header
from rackqc.dashboard.context import session_cache, store
from rackqc.read import queries
from rackqc.read.gearset import load_selection

dash.register_page(__name__, path="/models", name="Models", title="rackqc · Models", order=3)

#: Gear sets scored for the ladder at most: each step refits every gear set twice (two folds).
LADDER_LIMIT = 40


def layout(**_query):
    with store().connect() as conn:
        days = [d.isoformat() for d in queries.test_days(conn)]
    return html.Div([
        page_header("Models", "How well each model predicts the bench across the population, and how the "
                              "error falls as the effects the diagnosis finds are added one after another."),
        html.H3("Stored model versions"),
        html.Div(id=ids.MD_VERSIONS, children=_versions()),
        html.H3("Error as effects are added"),
        html.Div([
            html.Div([html.Label("Gear sets tested on"),
                      dcc.Dropdown(id=ids.MD_DAY, options=days, value=days[0] if days else None, clearable=False)],
                     className="control"),
            html.Button("Recompute", id=ids.MD_RUN, className="primary"),
        ], className="controls"),
        html.Div(id=ids.MD_STATUS),
        graph_card(ids.MD_LADDER, figures.empty_figure("computing the out-of-sample error of every model…"),
                   "Each gear set's rack-drive run: every effect fitted on half the run (interleaved blocks of "
                   "one rack pitch) and scored on the other half; effects in the order the population misses "
                   "them most often."),
    ])


def _versions():
    if store().missing_tables(("model_versions", "predictions")):
        return message("No model versions are stored in this store yet: the compute stage (`rackqc compute`, "
                       "part of `rackqc nightly`) stores them. The ladder below computes errors on the fly.",
                       "warning")
    with store().connect() as conn:
        table = queries.model_version_errors(conn)
    if table.empty:
        return message("Model versions exist but none has a prediction yet.", "warning")
    return graph_card(ids.MD_VERSIONS + "-chart", figures.versions_figure(table))


@callback(Output(ids.graph(ids.MD_LADDER), "figure"), Output(ids.MD_STATUS, "children"),
          Input(ids.MD_RUN, "n_clicks"), Input(ids.MD_DAY, "value"), State(ids.SESSION, "data"),
          background=True, progress=[Output(ids.MD_STATUS, "children")],
          running=[(Output(ids.MD_RUN, "disabled"), True, False)])
def ladder(set_progress, _clicks, day, session):
    from rackqc.read import diagnosis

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

    if ctx.triggered_id == ids.MD_RUN:
        errors, order, total = compute()
        session_cache().put(session, ("ladder", day), (errors, order, total))
    else:
        errors, order, total = session_cache().get(session, ("ladder", day), compute)
    n = errors["gear_set"].nunique() if not errors.empty else 0
    note = (f"{n} gear sets of {day}" + (f" (the latest of {total})" if total > n else "") +
            f"; effects added in order: {', '.join(order) or 'none is missing anywhere'}.")
    return figures.ladder_figure(errors), message(note, "info")
