"""The residual in the domains an engineer reasons in: pure functions returning plottable arrays.

Every function takes a residual (one channel, NaN where there is none) and the
run's coordinates, and returns plain arrays:

- :func:`per_space`: along the rack, one value per tooth space (which spaces);
- :func:`stroke_difference`: up- against down-stroke at the same positions;
- :func:`time_trend`: in time, a straight line and binned means;
- :func:`synchronous_average`: in the pinion-angle domain, binned by angle mod 360°;
- :func:`order_spectrum`: resampled on the pinion-angle or rack-position axis
  and Fourier transformed, in orders per pinion revolution or per rack pitch;
- :func:`time_spectrum`: the same in time, in Hz;
- :func:`rackqc.domain.kinematics.mesh_phase` (where the pinion's teeth mesh relative to the rack's tooth spaces) lives with the kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.physics.interpolate import along_stroke


@dataclass(frozen=True)
class Spectrum:
    """Amplitude spectrum: ``frequency`` (orders per period, or Hz), ``amplitude`` (channel unit, peak)."""

    frequency: np.ndarray
    amplitude: np.ndarray

    def peak(self, lowest: float = 0.0) -> tuple[float, float]:
        """(frequency, amplitude) of the largest line at or above ``lowest``."""
        keep = self.frequency >= lowest
        if not np.any(keep):
            return float("nan"), 0.0
        i = int(np.argmax(np.where(keep, self.amplitude, -np.inf)))
        return float(self.frequency[i]), float(self.amplitude[i])


def per_space(residual: np.ndarray, rack_position_mm: np.ndarray, space_position_mm: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual per tooth space: (space numbers 1..N, weighted mean, weight).

    Each sample counts for the two spaces it lies between with the model's own
    interpolation weights; a space no sample reaches has weight 0 and mean NaN.
    """
    r, ok = _finite(residual)
    weights = along_stroke(space_position_mm, np.eye(len(space_position_mm)), rack_position_mm).T
    weights = np.where(np.isfinite(weights) & ok[:, None], weights, 0.0)
    total = weights.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (weights.T @ np.where(ok, r, 0.0)) / total
    return np.arange(1, len(space_position_mm) + 1), np.where(total > 0, mean, np.nan), total


def stroke_difference(residual: np.ndarray, rack_position_mm: np.ndarray, direction: np.ndarray,
                      n_points: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(positions, up stroke, down stroke, up − down) on a common grid of rack positions (mm)."""
    r, ok = _finite(residual)
    s = np.asarray(rack_position_mm, dtype=float)
    d = np.asarray(direction)
    up, down = ok & (d > 0), ok & (d < 0)
    if not (up.any() and down.any()):
        grid = np.linspace(np.nanmin(s), np.nanmax(s), n_points)
        values = _on_grid(s[up | down], r[up | down], grid)
        return grid, values, np.full(n_points, np.nan), np.full(n_points, np.nan)
    grid = np.linspace(max(s[up].min(), s[down].min()), min(s[up].max(), s[down].max()), n_points)
    a, b = _on_grid(s[up], r[up], grid), _on_grid(s[down], r[down], grid)
    return grid, a, b, a - b


@dataclass(frozen=True)
class TimeTrend:
    """Straight line in time (slope per s, value at the middle of the run) and binned means."""

    slope: float
    at_mid: float
    t_mid: float
    bin_centres: np.ndarray
    bin_means: np.ndarray


def time_trend(residual: np.ndarray, time_s: np.ndarray, n_bins: int = 30) -> TimeTrend:
    r, ok = _finite(residual)
    t = np.asarray(time_s, dtype=float)[ok]
    r = r[ok]
    t_mid = 0.5 * (t.min() + t.max())
    slope, at_mid = np.polyfit(t - t_mid, r, 1)
    edges = np.linspace(t.min(), t.max(), n_bins + 1)
    centres, means = _binned(t, r, edges)
    return TimeTrend(float(slope), float(at_mid), float(t_mid), centres, means)


def synchronous_average(residual: np.ndarray, pinion_angle_deg: np.ndarray, n_bins: int = 72
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean residual per pinion-angle bin over all revolutions: (bin centres deg, means, counts)."""
    r, ok = _finite(residual)
    theta = np.mod(np.asarray(pinion_angle_deg, dtype=float)[ok], 360.0)
    edges = np.linspace(0.0, 360.0, n_bins + 1)
    idx = np.clip(np.digitize(theta, edges) - 1, 0, n_bins - 1)
    counts = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.bincount(idx, weights=r[ok], minlength=n_bins) / counts
    return 0.5 * (edges[1:] + edges[:-1]), means, counts


def order_spectrum(residual: np.ndarray, coordinate: np.ndarray, direction: np.ndarray,
                   period: float) -> Spectrum:
    """Amplitude spectrum along a coordinate, in orders per ``period`` of it.

    coordinate: pinion angle (deg, unwrapped; period 360 -> orders per pinion
    revolution) or rack position (mm; period = the rack pitch -> orders per
    pitch). Each stroke is resampled on a uniform grid of the coordinate,
    Hann-windowed and transformed; the strokes' amplitudes are averaged in power.
    """
    return _spectrum(residual, coordinate, direction, period)


def time_spectrum(residual: np.ndarray, time_s: np.ndarray, direction: np.ndarray) -> Spectrum:
    """Amplitude spectrum in time, frequencies in Hz (per stroke, averaged in power)."""
    return _spectrum(residual, time_s, direction, 1.0)


# --- helpers --------------------------------------------------------------------------------

def _finite(residual):
    r = np.asarray(residual, dtype=float)
    return r, np.isfinite(r)


def _on_grid(x, y, grid):
    order = np.argsort(x, kind="stable")
    return np.interp(grid, x[order], y[order], left=np.nan, right=np.nan)


def _binned(x, y, edges):
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    counts = np.bincount(idx, minlength=len(edges) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.bincount(idx, weights=y, minlength=len(edges) - 1) / counts
    return 0.5 * (edges[1:] + edges[:-1]), means


def _spectrum(residual, coordinate, direction, period) -> Spectrum:
    r, ok = _finite(residual)
    x = np.asarray(coordinate, dtype=float)
    d = np.asarray(direction)
    strokes = [ok & (d == v) for v in np.unique(d[ok])]
    strokes = [m for m in strokes if m.sum() >= 16]
    if not strokes:
        return Spectrum(np.zeros(0), np.zeros(0))
    span = min(np.ptp(x[m]) for m in strokes)
    n = min(m.sum() for m in strokes)
    step = span / (n - 1)
    power = np.zeros(n // 2 + 1)
    window = np.hanning(n)
    for m in strokes:
        xs = x[m]
        grid = xs.min() + step * np.arange(n) if np.ptp(xs) >= span else np.linspace(xs.min(), xs.max(), n)
        values = _on_grid(xs, r[m], grid)
        values = np.nan_to_num(values - np.nanmean(values))
        amp = 2.0 * np.abs(np.fft.rfft(values * window)) / window.sum()
        power += amp ** 2
    frequency = np.fft.rfftfreq(n, d=step) * period
    return Spectrum(frequency, np.sqrt(power / len(strokes)))
