"""How a plant's racks scatter: a statistical model fitted to measured racks, and racks drawn from it.

Per kind k of CMM value (helix angle L/R, pressure angle L/R, single pitch,
over-ball), the deviation from the drawing at tooth space j of one rack is

    d_kj = s_k · (a_k + b_k · u_j + σ_k · e_kj),    u_j from −0.5 (space 01) to +0.5 (space N)

- a_k, the rack's level (its mean deviation), and b_k, its trend along the
  rack (first to last space): the twelve numbers of a rack, drawn as one
  vector, so the correlation between the flanks (a heat-treatment batch tilts
  both helices) and between level and trend is the plant's own. Drawn either
  from the measured racks themselves (``empirical``, the default: a bootstrap
  of their twelve numbers, which keeps a plant's few heat-treatment batches as
  the clusters they are) or from a Gaussian of their mean and covariance
  (``gaussian``: smooth tails, but it spreads a few clusters into one bell);
- σ_k e_kj, what is left per space: in the ``empirical`` draw, the fitted
  residual of another measured rack (all kinds from the same one), so a
  damaged space (an over-ball bump of 10-25 µm at one space) stays one
  space's bump; in the ``gaussian`` draw, an AR(1) series along the rack with
  the plant's lag-1 correlation ρ_k and residual σ_k, less its own
  least-squares level and trend (a rack's fitted a_k and b_k already hold
  that part of its scatter: adding it again would widen every rack by the
  fit's leverage, 2/n of the variance);
- s_k, a scale of the whole deviation: 1 for the plant as it is; another
  value makes a process with the plant's shape but a different accuracy
  (:func:`class_scales`: the scale that makes an ISO 1328-1 class).

Units as the CMM reports: deg for angles, µm for pitch, mm for over-ball
(seed §4, the rack's CMM characteristics). What a bootstrap cannot give is a
rack unlike every measured one in its level, trend or residual; the Gaussian
draw gives those, at the price of spreading clusters and bumps into bells
(docs/tolerance.md compares the two on the sample plant).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rackqc.domain.product import Product
from rackqc.physics.analytical import stack_racks
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.quality.deviations import rack_deviations
from rackqc.pipeline.quality.iso1328 import class_from_table, rack_tolerance_tables_um

#: The kinds of CMM value the models read: name -> (RackGeometry field, plant word).
KINDS: dict[str, tuple[str, str]] = {
    "helix_l": ("helix_l_deg", "helix angle L"),
    "helix_r": ("helix_r_deg", "helix angle R"),
    "press_l": ("press_l_deg", "pressure angle L"),
    "press_r": ("press_r_deg", "pressure angle R"),
    "pitch": ("pitch_um", "single pitch"),
    "overball": ("overball_dev_mm", "over-ball"),
}
#: The unit each kind's deviation is in (as the CMM reports it).
KIND_UNITS = {"helix_l": "deg", "helix_r": "deg", "press_l": "deg", "press_r": "deg", "pitch": "µm", "overball": "mm"}
#: The toleranced characteristics a class or a what-if sets: name -> (kinds it scales, ISO 1328-1
#: characteristics that grade it, plant word). Over-ball is a tooth-thickness size, not a flank
#: tolerance of ISO 1328-1: every class keeps the plant's own over-ball scatter.
TOLERANCED: dict[str, tuple[tuple[str, ...], tuple[str, ...], str]] = {
    "helix": (("helix_l", "helix_r"), ("helix_slope",), "helix slope fHβ"),
    "profile": (("press_l", "press_r"), ("profile_slope",), "profile slope fHα"),
    "pitch": (("pitch",), ("single_pitch", "cumulative_pitch"), "pitch fp, Fp"),
}
#: Share of racks whose deviation a process "of class A" keeps within the class-A tolerance,
#: per characteristic: the 3σ share of a normal, a process capability of 1 in ISO 1328-1's terms.
PROCESS_COVERAGE = 0.9973
#: Racks a fit needs at least: twelve correlated numbers a rack, their covariance from fewer is noise.
MIN_RACKS = 30
#: Racks of the pilot draw that sets each class's scale (fixed seed: a class means the same racks
#: in every run; its own sampling error is part of the class's definition, not of the yield's interval).
PILOT_RACKS, PILOT_SEED = 50_000, 20_190_519


def groups() -> dict[str, str]:
    """The effects a share of the failures is given for: 'helix_l' (level and per-space scatter)
    and 'helix_l_trend' (trend along the rack), per kind -> plant word."""
    out = {}
    for kind, (_, word) in KINDS.items():
        out[kind] = word
        out[f"{kind}_trend"] = f"{word} trend along the rack"
    return out


@dataclass(frozen=True)
class ScatterModel:
    """The fitted scatter of a product's racks (module docstring): feature order is the levels
    of :data:`KINDS`, then their trends."""

    mean: np.ndarray          # (12,) mean of (a_k..., b_k...)
    cov: np.ndarray           # (12, 12)
    sigma: np.ndarray         # (6,) residual σ per kind, kind's unit
    rho: np.ndarray           # (6,) lag-1 correlation of the residual along the rack
    n_spaces: int
    n_racks: int              # racks fitted from
    features: np.ndarray      # (n_racks, 12): the fitted racks' own levels and trends
    residuals: np.ndarray     # (n_racks, 6, n_spaces): their fitted residuals (pitch: 0 at space 01)
    rows: np.ndarray          # (n_racks,) which racks of those given were fitted (the others miss a value)
    empirical: bool = True    # bootstrap features and residuals from the racks, else draw them Gaussian

    def correlation(self) -> np.ndarray:
        """Correlation matrix of the twelve rack features."""
        sd = np.sqrt(np.diag(self.cov))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(np.outer(sd, sd) > 0, self.cov / np.outer(sd, sd), 0.0)

    def as_dict(self) -> dict:
        """Per kind: level mean and σ, trend mean and σ, residual σ and ρ; the flanks' correlations."""
        sd = np.sqrt(np.diag(self.cov))
        k = len(KINDS)
        corr = self.correlation()
        kinds = {name: {"unit": KIND_UNITS[name], "level_mean": float(self.mean[i]), "level_sd": float(sd[i]),
                        "trend_mean": float(self.mean[k + i]), "trend_sd": float(sd[k + i]),
                        "residual_sd": float(self.sigma[i]), "residual_lag1": float(self.rho[i])}
                 for i, name in enumerate(KINDS)}
        names = list(KINDS)
        pairs = {"helix L-R level": corr[names.index("helix_l"), names.index("helix_r")],
                 "helix L-R trend": corr[k + names.index("helix_l"), k + names.index("helix_r")],
                 "pressure L-R level": corr[names.index("press_l"), names.index("press_r")]}
        return {"racks": self.n_racks, "draw": "empirical" if self.empirical else "gaussian", "kinds": kinds,
                "correlation": {p: float(v) for p, v in pairs.items()}}


def along_rack(n_spaces: int) -> np.ndarray:
    """u_j: −0.5 at space 01 .. +0.5 at space N (the sample plant's batch trends use the same span)."""
    return np.linspace(-0.5, 0.5, n_spaces)


def nominal(product: Product) -> dict[str, float]:
    """The drawing's value of each kind (deg, µm, mm): deviations are measured from these."""
    r = product.rack
    return {"helix_l": r.helix_angle_deg, "helix_r": r.helix_angle_deg, "press_l": r.normal_pressure_angle_deg,
            "press_r": r.normal_pressure_angle_deg, "pitch": 0.0, "overball": 0.0}


def deviations(product: Product, racks: RackGeometry) -> dict[str, np.ndarray]:
    """Per kind, the racks' deviations from the drawing (n_racks, n_spaces); pitch without space 01."""
    nom = nominal(product)
    out = {kind: np.atleast_2d(getattr(racks, field)) - nom[kind] for kind, (field, _) in KINDS.items()}
    out["pitch"] = out["pitch"][:, 1:]       # space 01 has no predecessor: its 0 is no measurement
    return out


def fit_scatter(product: Product, racks: RackGeometry | list[RackGeometry], empirical: bool = True,
                keep: np.ndarray | None = None) -> ScatterModel:
    """The scatter model of measured racks (stacked, or a list); racks with a missing value, or not in
    ``keep`` (a boolean mask), are left out. empirical: bootstrap the racks' levels, trends and residuals
    (else draw them from their Gaussian).

    Raises ValueError when fewer than :data:`MIN_RACKS` complete racks remain.
    """
    stacked = stack_racks(racks)
    devs = deviations(product, stacked)
    complete = np.all([np.isfinite(d).all(axis=1) for d in devs.values()], axis=0)
    if keep is not None:
        complete &= np.asarray(keep, bool)
    if complete.sum() < MIN_RACKS:
        raise ValueError(f"product {product.id}: {int(complete.sum())} measured racks without a missing CMM value, "
                         f"the scatter fit needs at least {MIN_RACKS}")
    n = stacked.position_mm.shape[1]
    u = along_rack(n)
    levels, trends, sigma, rho = [], [], [], []
    residuals = np.zeros((int(complete.sum()), len(KINDS), n))
    for i, (kind, d) in enumerate(devs.items()):
        d = d[complete]
        x = u[1:] if kind == "pitch" else u
        design = np.column_stack([np.ones_like(x), x])
        coef, *_ = np.linalg.lstsq(design, d.T, rcond=None)          # (2, n_racks)
        resid = d - (design @ coef).T
        residuals[:, i, n - resid.shape[1]:] = resid
        levels.append(coef[0])
        trends.append(coef[1])
        dof = resid.size - 2 * resid.shape[0]
        sigma.append(np.sqrt(np.sum(resid ** 2) / dof))
        power = np.sum(resid[:, :-1] ** 2)
        rho.append(float(np.clip(np.sum(resid[:, :-1] * resid[:, 1:]) / power, -0.95, 0.95)) if power > 0 else 0.0)
    features = np.column_stack(levels + trends)
    return ScatterModel(features.mean(axis=0), np.cov(features, rowvar=False), np.array(sigma), np.array(rho),
                        n, int(complete.sum()), features, residuals, np.flatnonzero(complete), empirical)


@dataclass(frozen=True)
class Latent:
    """The random draws behind a block of racks: the same draws make the same racks at every
    scale (common random numbers), so classes differ by their accuracy alone, not by their luck."""

    features: np.ndarray      # (n, 12) standard normal (the Gaussian draw)
    pick: np.ndarray          # (n,) which fitted rack's features (the empirical draw)
    pick_residual: np.ndarray  # (n,) which fitted rack's residuals (the empirical draw)
    residual: np.ndarray      # (n, 6, n_spaces) standard normal (the Gaussian draw)

    @classmethod
    def draw(cls, model: ScatterModel, n: int, rng: np.random.Generator) -> Latent:
        return cls(rng.standard_normal((n, model.mean.size)), rng.integers(0, model.n_racks, n),
                   rng.integers(0, model.n_racks, n), rng.standard_normal((n, len(KINDS), model.n_spaces)))

    def __len__(self) -> int:
        return self.features.shape[0]

    def take(self, rows) -> Latent:
        return Latent(self.features[rows], self.pick[rows], self.pick_residual[rows], self.residual[rows])


def _cov_root(cov: np.ndarray) -> np.ndarray:
    """A matrix L with L Lᵀ = cov, for a covariance that may be only semi-definite (a kind never varies)."""
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))


def _ar1(eps: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Unit-variance AR(1) series along the last axis from white noise eps (n, kinds, spaces)."""
    out = np.empty_like(eps)
    out[..., 0] = eps[..., 0]
    r = rho[None, :]
    keep = np.sqrt(1.0 - r ** 2)
    for j in range(1, eps.shape[-1]):
        out[..., j] = r * out[..., j - 1] + keep * eps[..., j]
    return out


def draw_racks(product: Product, model: ScatterModel, latent: Latent, scales: dict[str, float] | None = None,
               perfect: frozenset[str] = frozenset()) -> RackGeometry:
    """Racks (stacked, fields (n, n_spaces)) from latent draws.

    scales: kind -> s_k (default 1: the plant as fitted). perfect: groups of :func:`groups` made
    exactly to the drawing ('helix_l' its level and scatter, 'helix_l_trend' its trend).
    """
    scales = scales or {}
    k = len(KINDS)
    feats = (model.features[latent.pick] if model.empirical
             else model.mean + latent.features @ _cov_root(model.cov).T)        # (n, 12)
    if model.empirical:
        resid = model.residuals[latent.pick_residual]                          # (n, 6, spaces), kind's unit
    else:
        resid = _ar1(latent.residual, model.rho) * model.sigma[None, :, None]
    u = along_rack(model.n_spaces)
    base = RackGeometry.perfect(product)
    nom = nominal(product)
    n = len(latent)
    fields = {}
    for i, (kind, (field, _)) in enumerate(KINDS.items()):
        first = 1 if kind == "pitch" else 0      # space 01 has no pitch deviation
        x = u[first:]
        dev = np.zeros((n, model.n_spaces))
        if kind not in perfect:
            # The fitted level and trend of a rack already hold its scatter's share along [1, u]:
            # a drawn scatter keeps only what is orthogonal to them, as a fitted residual is.
            scatter = resid[:, i, first:] if model.empirical else _orthogonal(resid[:, i, first:], x)
            dev[:, first:] += feats[:, i:i + 1] + scatter
        if f"{kind}_trend" not in perfect:
            dev[:, first:] += feats[:, k + i:k + i + 1] * x
        fields[field] = nom[kind] + scales.get(kind, 1.0) * dev
    return RackGeometry(position_mm=np.broadcast_to(base.position_mm, (n, model.n_spaces)).copy(), **fields)


def _orthogonal(e: np.ndarray, x: np.ndarray) -> np.ndarray:
    """e (n, spaces) minus its least-squares level and trend along x: (I − H) e, H the hat matrix of [1, x]."""
    design = np.column_stack([np.ones_like(x), x])
    hat = design @ np.linalg.solve(design.T @ design, design.T)
    return e - e @ hat.T


def characteristic_quantiles_um(product: Product, racks: RackGeometry) -> dict[str, float]:
    """Per ISO 1328-1 characteristic, the :data:`PROCESS_COVERAGE` quantile of the racks' deviation, µm."""
    dev = rack_deviations(product, racks)
    values = {"single_pitch": dev.single_pitch_um, "cumulative_pitch": dev.cumulative_pitch_um,
              "helix_slope": dev.helix_slope_um, "profile_slope": dev.profile_slope_um}
    return {name: float(np.nanquantile(v, PROCESS_COVERAGE)) for name, v in values.items()}


def pilot_quantiles_um(product: Product, model: ScatterModel) -> dict[str, float]:
    """The quantiles of :func:`characteristic_quantiles_um` for the plant's own scatter (pilot draw)."""
    latent = Latent.draw(model, PILOT_RACKS, np.random.default_rng(PILOT_SEED))
    return characteristic_quantiles_um(product, draw_racks(product, model, latent))


def characteristic_scale(product: Product, quantiles_um: dict[str, float], characteristic: str,
                         flank_class: int) -> float:
    """s that puts the plant's ``characteristic`` (a :data:`TOLERANCED` name) at ``flank_class``:
    the largest scale whose rack deviations stay within the class's ISO 1328-1 tolerances on
    :data:`PROCESS_COVERAGE` of racks (a deviation is a maximum of |·| over spaces: it scales with s)."""
    tables = rack_tolerance_tables_um(product)
    _, iso, _ = TOLERANCED[characteristic]
    return min(float(tables[name][flank_class - 1]) / quantiles_um[name] for name in iso)


def class_scales(product: Product, quantiles_um: dict[str, float], flank_class: int) -> dict[str, float]:
    """kind -> s_k of a process of ISO 1328-1 ``flank_class`` in every toleranced characteristic, the
    plant's shape of scatter kept; over-ball stays the plant's."""
    scales = {}
    for name, (kinds, _, _) in TOLERANCED.items():
        s = characteristic_scale(product, quantiles_um, name, flank_class)
        scales |= {kind: s for kind in kinds}
    return scales


def plant_classes(product: Product, quantiles_um: dict[str, float]) -> dict[str, int]:
    """The class the plant's own scatter makes per ISO 1328-1 characteristic (12: worse than 11)."""
    tables = rack_tolerance_tables_um(product)
    return {name: int(class_from_table(q, tables[name])) for name, q in quantiles_um.items()}
