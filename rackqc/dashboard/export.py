"""CSV export of any graph: the full-resolution data the server kept for it, else what it plots.

Headers carry the plant's word and unit (``measured yoke travel [µm]``, from rackqc.domain.channels);
values are rounded to the channel's resolution, so a file shows 0.0132, never 0.013200000000000003.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from dash import ctx, dcc, no_update

from rackqc.dashboard.context import session_cache
from rackqc.dashboard.figures import figure_frame
from rackqc.domain.channels import CHANNELS, rounded

#: Significant digits of a plotted value whose channel a figure does not name (its axis title has the unit).
PLOTTED_DIGITS = 6


def _round_to(values: pd.Series, resolution: float) -> pd.Series:
    return values.astype(float).map(lambda v: rounded(v, resolution))


def series_export(frame: pd.DataFrame) -> pd.DataFrame:
    """A wide frame of series (``rack_position``, ``<source>:<channel>``, …) with headers in words and
    units and values at each channel's resolution; other columns (``direction``) as they are."""
    out = {}
    for column in frame.columns:
        source, _, name = column.rpartition(":")
        channel = CHANNELS.get(name)
        if channel is None:
            out[column] = frame[column]
            continue
        header = f"{source} {channel.header()}" if source else channel.header()
        out[header] = _round_to(frame[column], channel.resolution)
    return pd.DataFrame(out)


def plotted_export(frame: pd.DataFrame) -> pd.DataFrame:
    """:func:`figure_frame`'s long table with x and y to :data:`PLOTTED_DIGITS` significant digits."""
    frame = frame.copy()
    for column in ("x", "y"):
        numbers = pd.to_numeric(frame[column], errors="coerce")
        is_number = numbers.notna() & frame[column].map(lambda v: not isinstance(v, str))
        frame[column] = frame[column].astype(object)
        frame.loc[is_number, column] = [float(f"{v:.{PLOTTED_DIGITS}g}") if np.isfinite(v) else v
                                        for v in numbers[is_number]]
    return frame


def csv_download(n_clicks, figure, session):
    if not n_clicks or not figure:
        return no_update
    name = ctx.triggered_id["graph"]
    key = ((figure.get("layout") or {}).get("meta") or {}).get("export")
    frame = session_cache().peek(session, ("export", key)) if key else None
    frame = series_export(frame) if isinstance(frame, pd.DataFrame) else plotted_export(figure_frame(figure))
    return dcc.send_data_frame(frame.to_csv, f"rackqc-{name}.csv", index=False)
