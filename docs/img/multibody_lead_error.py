"""Makes multibody_lead_error.png for docs/models.md, "Single-error racks against the analytical model".

    pip install -e .[docs] && python docs/img/multibody_lead_error.py

Why the multibody model lifts the rack less than seed eq. 16 for a lead error
with the seed's K per whole flank: the HELIX_R_07 = 26.02° signature with the
whole mesh and with space 07 alone carrying the rack (every other space lowered
out of reach), and the ratio multibody / eq. 16 of the three single errors
against c = the mesh's compression under the preload / eq. 16's misfit, swept
by the contact stiffness and by the size of the error. Prints the figures.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel
from rackqc.physics.multibody.contact import RACK_PINION_STIFFNESS_N_PER_MM as K_SEED

ROOT = Path(__file__).parents[2]
PRODUCT = read_product(ROOT / "tests" / "data" / "products" / "RP7-M20.toml")
PERFECT = RackGeometry.perfect(PRODUCT)
Y, P_T = PERFECT.position_mm, PRODUCT.transverse_pitch_mm
ANALYTICAL = AnalyticalModel(PRODUCT)


def one(field, space, value, rack=PERFECT):
    values = getattr(rack, field).copy()
    values[space - 1] = value
    return rack.with_changes(**{field: values})


def alone(rack, space, drop_mm):
    """``rack`` with every space but ``space`` lowered by drop_mm: only that space can touch."""
    lowered = np.full(rack.n_spaces, -drop_mm)
    lowered[space - 1] = rack.overball_dev_mm[space - 1]
    return rack.with_changes(overball_dev_mm=lowered)


def stroke(first, last, step=0.05):
    s = np.arange(Y[first - 1] - 2 * P_T, Y[last - 1] + 2 * P_T, step)
    return s, Kinematics(s * 0, s, np.ones(s.size, int), s)


def signature(model, rack, perfect, kin):
    mb, ref = model.predict(rack, kin), model.predict(perfect, kin)
    return mb.yoke_position_um - ref.yoke_position_um, mb.rack_roll_deg - ref.rack_roll_deg, ref


def peak(values):
    return values[np.nanargmax(np.abs(values))]


def ratios(rack, first, last, factor):
    """(c, yoke ratio, roll ratio) of one single-error rack at K = factor · K_seed."""
    _, kin = stroke(first, last)
    yoke, roll, ref = signature(MultibodyModel(PRODUCT, stiffness_N_per_mm=K_SEED * factor, facet_size_mm=None),
                                rack, PERFECT, kin)
    an = ANALYTICAL.predict(rack, kin)
    an_yoke, an_roll = peak(an.yoke_position_um), peak(an.rack_roll_deg)
    c = abs(ref.yoke_position_um.mean()) / abs(an_yoke)
    return c, peak(yoke) / an_yoke, (peak(roll) / an_roll if an_roll else np.nan)


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    helix = one("helix_r_deg", 7, 26.02)
    s, kin = stroke(7, 7)
    an = ANALYTICAL.predict(helix, kin)
    curves = {"multibody, seed K per flank": signature(MultibodyModel(PRODUCT, facet_size_mm=None), helix,
                                                       PERFECT, kin),
              "multibody, K per node of chord facets (default)": signature(MultibodyModel(PRODUCT), helix,
                                                                           PERFECT, kin)}
    # Space 07 alone: valid where lowering the others twice as far changes nothing (they carry no load).
    alone_model = MultibodyModel(PRODUCT, facet_size_mm=None)
    near, far = (signature(alone_model, alone(helix, 7, d), alone(PERFECT, 7, d), kin) for d in (0.05, 0.1))
    holds = np.abs(near[2].yoke_position_um - far[2].yoke_position_um) < 1e-6
    curves["space 07 alone, seed K per flank"] = tuple(np.where(holds, v, np.nan) for v in near[:2]) + (near[2],)
    face_end = Y[6] - PRODUCT.rack.face_width_mm / 2 * np.tan(np.radians(PRODUCT.rack.helix_angle_deg))
    for col, (an_values, unit) in enumerate(((an.yoke_position_um, "yoke travel (µm)"),
                                             (an.rack_roll_deg, "rack roll (deg)"))):
        ax = axes[0, col]
        ax.plot(s, an_values, "k--", label="analytical (eq. 16 / eq. 12-14)")
        for (label, values), colour in zip(curves.items(), ("C0", "C1", "C2")):
            ax.plot(s, values[col], colour, label=label)
        for j in (6, 7, 8):
            ax.axvline(Y[j - 1], color="0.85", lw=0.8, zorder=0)
        ax.axvline(face_end, color="C3", lw=0.8, ls=":", label="space 07's R flank at face end x = +k/2")
        ax.set_title(f"HELIX_R_07 = 26.02°: {unit.split(' (')[0]} signature", fontsize=10)
        ax.set_xlabel("rack position s (mm); grey: centres of spaces 06-08")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    centre = np.argmin(np.abs(s - Y[6]))
    for label, values in curves.items():
        print(f"{label}: yoke peak {peak(values[0]):+.3f} µm at s - y07 = {s[np.nanargmax(np.abs(values[0]))] - Y[6]:+.2f} mm,"
              f" at y07 {values[0][centre]:+.3f} µm; roll peak {peak(values[1]):+.4f} deg, at y07 {values[1][centre]:+.4f}")
    print(f"analytical: yoke peak {peak(an.yoke_position_um):+.3f} µm, roll {peak(an.rack_roll_deg):+.4f} deg; "
          f"space 07 alone holds the rack over s - y07 in [{s[holds].min() - Y[6]:+.2f}, {s[holds].max() - Y[6]:+.2f}] mm")

    factors = [1, 2, 5, 10, 20, 50, 100, 147]          # 147: K per node of chord facets (the default)
    cases = {"HELIX_R_07 +0.02°, K swept": (helix, 7, 7),
             "PITCH_10 +8 µm, K swept": (one("pitch_um", 10, 8.0), 9, 10),
             "OVERBALL_13 +5 µm, K swept": (one("overball_dev_mm", 13, 0.005), 13, 13)}
    ax_y, ax_r = axes[1]
    for (label, (rack, first, last)), colour in zip(cases.items(), ("C0", "C1", "C2")):
        points = np.array([ratios(rack, first, last, f) for f in factors])
        ax_y.semilogx(points[:, 0], points[:, 1], colour + "o-", label=label)
        if label.startswith("HELIX"):
            ax_r.semilogx(points[:, 0], points[:, 2], colour + "o-", label=label)
        for f, (c, ry, rr) in zip(factors, points):
            print(f"{label} x{f}: c {c:.4f}, yoke ratio {ry:.3f}, roll ratio {rr:.3f}")
    errors = [0.005, 0.01, 0.04, 0.1]
    sized = np.array([ratios(one("helix_r_deg", 7, 26.0 + e), 7, 7, 1) for e in errors])
    ax_y.semilogx(sized[:, 0], sized[:, 1], "C3s", label="HELIX_R_07 error size swept, seed K")
    ax_r.semilogx(sized[:, 0], sized[:, 2], "C3s", label="HELIX_R_07 error size swept, seed K")
    for e, (c, ry, rr) in zip(errors, sized):
        print(f"HELIX_R_07 +{e}° seed K: c {c:.4f}, yoke ratio {ry:.3f}, roll ratio {rr:.3f}")
    for ax, what in ((ax_y, "yoke"), (ax_r, "roll")):
        ax.axhspan(0.8, 1.2, color="0.9", zorder=0)
        ax.set_xlabel("c = mesh compression under the preload / eq. 16's misfit")
        ax.set_ylabel(f"multibody / analytical {what} peak")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    ax_y.set_title("the rigid eq. 16 holds where c is small (grey: ±20 %)", fontsize=10)
    ax_r.set_title("lead-error roll: the same governing ratio", fontsize=10)
    fig.tight_layout()
    fig.savefig(Path(__file__).with_suffix(".png"), dpi=90)


if __name__ == "__main__":
    main()
