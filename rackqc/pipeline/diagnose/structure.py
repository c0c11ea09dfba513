"""What is left in a residual no candidate explains, described in the engineer's domains.

Each domain is a small linear model of the remaining residual r (mean removed):

==================  =========================================================
direction           ±1 with the stroke direction (hysteresis, friction)
time_trend          a straight line in time (drift)
position            a cubic in rack position, the same in both strokes (bow)
tooth_space         one value per tooth space beyond the smooth and pinion-locked
                    shapes, the same in both strokes (which spaces stand out)
pinion_angle        the synchronous average over pinion revolutions
periodic            the strongest line of the time spectrum, fitted both as
                    locked to time and as locked to rack position; the better
                    one names the domain (Hz, or orders per rack pitch and
                    per pinion revolution)
==================  =========================================================

A domain is reported when it accounts for at least :data:`MIN_FRACTION` of r's
sum of squares and for more than :data:`NOISE_FACTOR` times what the noise
model alone would put there. Domains overlap (a drift is also a stroke
difference); each fraction is that domain's alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.pipeline.diagnose.domains import per_space, synchronous_average, time_spectrum
from rackqc.pipeline.diagnose.noise import NoiseModel, space_basis, structure_blocks

MIN_FRACTION = 0.1
NOISE_FACTOR = 3.0
#: Synchronous-average bins per pinion tooth.
BINS_PER_TOOTH = 4
#: A periodic line whose other reading (time / position) explains this share of the better one is ambiguous.
AMBIGUOUS = 0.98


@dataclass(frozen=True)
class Structure:
    """One domain of unexplained structure in one channel."""

    channel: str
    domain: str
    description: str
    fraction_of_residual: float
    detail: dict = field(default_factory=dict)


def describe_structure(channel: str, label: str, unit: str, residual: np.ndarray, kin: Kinematics,
                       noise: NoiseModel, product: Product, space_position_mm: np.ndarray) -> list[Structure]:
    """The domains that hold the structure of ``residual`` (at the samples ``kin`` describes), largest first.

    label: the channel's short name for the text; unit: its unit.
    """
    r = residual - residual.mean()
    total = float(r @ r)
    if total <= 0:
        return []
    found = []
    for domain, columns, text, detail in _domains(r, unit, kin, product, space_position_mm):
        span = _span(columns)
        explained, fitted = _projection(span, r)
        if explained / total < MIN_FRACTION or explained <= NOISE_FACTOR * _noise_share(span, noise):
            continue
        words = text(fitted) if callable(text) else text
        found.append(Structure(channel, domain, f"{label}: {words}", round(explained / total, 4), detail))
    return sorted(found, key=lambda s: -s.fraction_of_residual)


def _domains(r, unit, kin: Kinematics, product: Product, space_position_mm):
    s = np.asarray(kin.rack_position_mm, dtype=float)
    t = np.asarray(kin.time_s, dtype=float)
    d = np.asarray(kin.direction, dtype=float)
    theta = np.asarray(kin.pinion_angle_deg, dtype=float)

    if np.ptp(d) > 0:
        yield ("direction", (d - d.mean())[:, None],
               lambda f: f"the strokes differ by a constant {_ptp_pair(f, d):.3g} {unit} (up − down) whatever "
                         f"the position: direction dependent, like friction or hysteresis", {})
    t_mid = 0.5 * (t.min() + t.max())
    yield ("time_trend", (t - t_mid)[:, None],
           lambda f: f"a linear trend in time ({_slope(f, t):.3g} {unit}/s over the run), not in position: "
                     f"the strokes disagree where they pass at different times", {})
    blocks = structure_blocks(s, theta, product.pinion.teeth)
    yield ("position", blocks["position"],
           lambda f: f"a smooth low-order shape along rack position ({np.ptp(f):.3g} {unit} peak to peak), "
                     f"the same in both strokes", {})
    B = space_basis(space_position_mm, s)
    if B.shape[1] and np.all(np.isfinite(B)):
        # Per-space structure beyond what is smooth or pinion-locked: the spaces themselves.
        smooth = np.column_stack([np.ones(len(s))] + list(blocks.values()))
        high = B - smooth @ np.linalg.lstsq(smooth, B, rcond=None)[0]
        numbers, peak = _standing_out(r, s, space_position_mm)
        listed = ", ".join(f"{j:02d}" for j in numbers)
        yield ("tooth_space", high,
               "tooth space by tooth space (beyond any smooth or pinion-locked shape), the same in both strokes"
               + (f"; spaces {listed} stand out (up to {peak:.3g} {unit})" if numbers else ""),
               {"spaces": [int(j) for j in numbers]})
    if "pinion" in blocks:
        bins = BINS_PER_TOOTH * product.pinion.teeth
        orders = _pinion_orders(r, theta, bins)
        revs = np.ptp(theta) / 360.0
        yield ("pinion_angle", _angle_bins(theta, bins),
               f"locked to the pinion angle (synchronous average over {revs:.1f} revolutions), "
               f"order{'s' if len(orders) > 1 else ''} {', '.join(str(k) for k in orders)} per pinion revolution",
               {"orders_per_revolution": orders})
    periodic = _periodic(r, unit, s, t, d, product)
    if periodic is not None:
        yield periodic[0], periodic[1], periodic[2], periodic[3]


#: A domain's columns whose Gram matrix has eigenvalues within this ratio are spanned from it:
#: the basis is then orthonormal to ~1e-10, and each column is far above lstsq's rank cutoff.
GRAM_CONDITION = 1e6


def _span(columns: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the span of ``columns`` with their means removed (one serves the
    projection and the noise share). From the Gram matrix's eigenvectors when it is well
    conditioned (:data:`GRAM_CONDITION`; half the cost of an SVD); else from an SVD, whose
    singular values below lstsq's and matrix_rank's cutoff (ε·max(n, k) of the largest) are
    left out, as those two functions leave them out."""
    Z = columns - columns.mean(axis=0)
    w, V = np.linalg.eigh(Z.T @ Z)
    if w.size and w[0] > 0 and w[-1] <= GRAM_CONDITION * w[0]:
        return Z @ (V / np.sqrt(w))
    U, S, _ = np.linalg.svd(Z, full_matrices=False)
    cutoff = S.max(initial=0.0) * max(Z.shape) * np.finfo(float).eps
    return U[:, S > cutoff]


def _projection(span: np.ndarray, r: np.ndarray) -> tuple[float, np.ndarray]:
    """(sum of squares, values) of r's projection on the span (:func:`_span`)."""
    fitted = span @ (span.T @ r)
    return float(fitted @ fitted), fitted


def _noise_share(span: np.ndarray, noise: NoiseModel) -> float:
    """Expected sum of squares noise alone puts into the span (:func:`_span`): tr(P Σ)."""
    share = noise.sigma_white ** 2 * span.shape[1]
    if noise.sigma_space > 0 and noise.basis.size:
        share += noise.sigma_space ** 2 * float(np.sum((span.T @ noise.basis) ** 2))
    return share


def _ptp_pair(fitted, d) -> float:
    return float(fitted[d > 0].mean() - fitted[d < 0].mean()) if np.any(d < 0) else 0.0


def _slope(fitted, t) -> float:
    return float(np.polyfit(t, fitted, 1)[0])


def _standing_out(r, s, space_position_mm) -> tuple[list[int], float]:
    """Spaces whose mean residual lies beyond 3 robust σ of the spaces' spread."""
    numbers, means, weight = per_space(r, s, space_position_mm)
    ok = weight > 0.5 * np.nanmax(weight)
    if ok.sum() < 3:
        return [], 0.0
    m = means[ok] - np.median(means[ok])
    spread = 1.4826 * np.median(np.abs(m))
    out = np.abs(m) > 3 * spread if spread > 0 else np.zeros_like(m, dtype=bool)
    return [int(j) for j in numbers[ok][out]], float(np.abs(m[out]).max()) if out.any() else 0.0


def _angle_bins(theta, bins) -> np.ndarray:
    idx = np.clip((np.mod(theta, 360.0) / (360.0 / bins)).astype(int), 0, bins - 1)
    onehot = np.zeros((len(theta), bins))
    onehot[np.arange(len(theta)), idx] = 1.0
    return onehot[:, 1:]               # one bin is the mean


def _pinion_orders(r, theta, bins) -> list[int]:
    """Strongest orders per revolution of the synchronous average (those within half of the largest)."""
    _, means, counts = synchronous_average(r, theta, bins)
    means = np.where(counts > 0, means, 0.0)
    amp = np.abs(np.fft.rfft(means - means.mean()))[1:]
    if not amp.size or amp.max() <= 0:
        return []
    orders = np.argsort(-amp)[:3] + 1
    return sorted(int(k) for k in orders if amp[k - 1] >= 0.5 * amp.max())


def _periodic(r, unit, s, t, d, product: Product):
    """The strongest periodic line: fitted as locked to time and as locked to position; the better wins."""
    duration = np.ptp(t)
    spectrum = time_spectrum(r, t, d)
    strokes = max(len(np.unique(d)), 1)
    f0, _ = spectrum.peak(lowest=2.0 * strokes / duration)
    if not np.isfinite(f0) or f0 <= 0:
        return None
    step = spectrum.frequency[1] - spectrum.frequency[0]
    trials = np.linspace(f0 - step, f0 + step, 21)
    speed = float(np.median(np.abs(np.diff(s)) / np.diff(t)))
    # The line's frequency refined separately as locked to time and as locked to position (same speed).
    in_time, i = _best_line(t, trials, r)
    in_position, j = _best_line(s, trials / speed, r) if speed > 0 else (0.0, i)
    f, f_s = trials[i], trials[j]
    pitch, per_rev = product.transverse_pitch_mm, product.travel_per_rev_mm
    # At some phases the two strokes cannot tell time from position (docs/diagnosis.md): then say so.
    close = min(in_time, in_position) >= AMBIGUOUS * max(in_time, in_position)
    lam = speed / f_s if speed > 0 else np.inf
    along = (f"period {lam:.3g} mm along the rack ({pitch / lam:.3g} per rack pitch, "
             f"{per_rev / lam:.3g} per pinion revolution)")
    both = (f"periodic at {f:.3g} Hz in time or, as well, with {along}: at this phase the two strokes cannot "
            f"tell time from position")
    if in_time >= in_position:
        amplitude = np.sqrt(2 * in_time / len(r))
        text = both if close else (f"periodic in time at {f:.3g} Hz, not locked to rack position or pinion "
                                   f"angle: at the same position the strokes do not repeat it")
        return ("periodic_time", _sinusoid(t, f), f"{text} ({amplitude:.3g} {unit} amplitude)",
                {"frequency_hz": round(float(f), 4), "ambiguous": bool(close)})
    amplitude = np.sqrt(2 * in_position / len(r))
    text = both if close else f"periodic along the rack, {along}, the same in both strokes"
    return ("periodic_position", _sinusoid(s, 1.0 / lam), f"{text} ({amplitude:.3g} {unit} amplitude)",
            {"orders_per_pitch": round(float(pitch / lam), 4), "orders_per_revolution": round(float(per_rev / lam), 4),
             "period_mm": round(float(lam), 4), "ambiguous": bool(close)})


def _best_line(x: np.ndarray, frequencies: np.ndarray, r: np.ndarray) -> tuple[float, int]:
    """(sum of squares explained, index of its frequency) of the best of the sinusoids at ``frequencies`` (per unit
    of x), each fitted to r with its mean removed; ties go to the highest frequency.

    All trials at once: per trial the 2 × 2 normal equations of (cos, sin), solved on the
    eigenvectors above lstsq's cutoff — the same projection as a least-squares fit per trial.
    The trials are evenly spaced (a refinement around a spectral line), so each trial's
    exp(2πi·f·x) is the previous one's times exp(2πi·Δf·x): two complex exponentials instead of
    one per trial (a relative error of ~trials·ε, far below any decision made with the result)."""
    x = np.asarray(x, dtype=float)
    frequencies = np.asarray(frequencies, dtype=float)
    Z = np.empty((len(x), len(frequencies)), dtype=complex)           # (samples, trials)
    Z[:, 0] = np.exp(2j * np.pi * frequencies[0] * x)
    if len(frequencies) > 1:
        turn = np.exp(2j * np.pi * (frequencies[1] - frequencies[0]) * x)
        for j in range(1, len(frequencies)):
            Z[:, j] = Z[:, j - 1] * turn
    C, S = Z.real - Z.real.mean(axis=0), Z.imag - Z.imag.mean(axis=0)
    G = np.empty((len(frequencies), 2, 2))
    G[:, 0, 0], G[:, 1, 1] = (C * C).sum(axis=0), (S * S).sum(axis=0)
    G[:, 0, 1] = G[:, 1, 0] = (C * S).sum(axis=0)
    b = np.stack([r @ C, r @ S], axis=1)
    w, V = np.linalg.eigh(G)
    # lstsq drops singular values below ε·max(n, 2) of the largest; eigenvalues are their squares.
    keep = w > (max(len(r), 2) * np.finfo(float).eps) ** 2 * w.max(axis=1, keepdims=True)
    c = (np.swapaxes(V, 1, 2) @ b[:, :, None])[:, :, 0]
    explained = np.where(keep, c * c / np.where(keep, w, 1.0), 0.0).sum(axis=1)
    best = len(explained) - 1 - int(np.argmax(explained[::-1]))
    return float(explained[best]), best


def _sinusoid(x, frequency) -> np.ndarray:
    phase = 2 * np.pi * frequency * np.asarray(x, dtype=float)
    return np.column_stack([np.cos(phase), np.sin(phase)])
