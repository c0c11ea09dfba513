"""Server-side downsampling of long series (MinMaxLTTB, the algorithm plotly-resampler uses).

The browser gets at most a few thousand points per trace whatever the run's
length; zooming asks the server again for the visible range at full detail.
"""

from __future__ import annotations

import numpy as np
from tsdownsample import MinMaxLTTBDownsampler

#: Points per trace and stroke: one or two per pixel column of a plot (MinMax keeps every peak);
#: zooming in fetches the visible range at full resolution.
MAX_POINTS = 600


def downsample(x: np.ndarray, y: np.ndarray, x_range: tuple[float, float] | None = None,
               max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) sorted by x, within ``x_range``, NaNs dropped, reduced to ``max_points`` by MinMaxLTTB,
    as float32."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    keep = np.isfinite(x) & np.isfinite(y)
    if x_range is not None:
        lo, hi = sorted(x_range)
        keep &= (x >= lo) & (x <= hi)
    x, y = x[keep], y[keep]
    order = np.argsort(x, kind="stable")
    x, y = np.ascontiguousarray(x[order]), np.ascontiguousarray(y[order])
    if len(x) > max_points:
        index = MinMaxLTTBDownsampler().downsample(x, y, n_out=max_points)
        x, y = x[index], y[index]
    # float32 halves what the browser downloads and parses; 7 digits are beyond any sensor here.
    return x.astype(np.float32), y.astype(np.float32)
