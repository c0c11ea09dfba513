"""CSV export of any graph: the full-resolution data the server kept for it, else what it plots."""

from __future__ import annotations

import pandas as pd
from dash import ctx, dcc, no_update

from rackqc.dashboard.context import session_cache
from rackqc.dashboard.figures import figure_frame


def csv_download(n_clicks, figure, session):
    if not n_clicks or not figure:
        return no_update
    name = ctx.triggered_id["graph"]
    key = ((figure.get("layout") or {}).get("meta") or {}).get("export")
    frame = session_cache().peek(session, ("export", key)) if key else None
    if not isinstance(frame, pd.DataFrame):
        frame = figure_frame(figure)
    return dcc.send_data_frame(frame.to_csv, f"rackqc-{name}.csv", index=False)
