"""Makes multibody_perfect_mesh.png for docs/models.md, "Seed benchmark: the perfect rack".

    pip install -e .[docs] && python docs/img/multibody_perfect_mesh.py

The perfect rack's yoke and roll ripple of the multibody model (RP7-M20): along
the stroke against the contact-line length of the rigid perfect mesh, and its
peak-to-peak against the flank stiffness (the seed's K per whole flank, up to K per
node of chord facets, the default), the Gauss nodes and the face width (overlap
ratio ε_β). Prints the figures the docs quote.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel
from rackqc.physics.multibody.contact import CHORD_FACET_MM
from rackqc.physics.multibody.contact import RACK_PINION_STIFFNESS_N_PER_MM as K_SEED
from rackqc.physics.multibody.contact_lines import perfect_contact_lines

ROOT = Path(__file__).parents[2]
PRODUCT = read_product(ROOT / "tests" / "data" / "products" / "RP7-M20.toml")
P_T = PRODUCT.transverse_pitch_mm
AXIAL_PITCH = math.pi * PRODUCT.rack.normal_module_mm / math.sin(math.radians(PRODUCT.rack.helix_angle_deg))


def with_face_width(width_mm):
    return PRODUCT.model_copy(update={"rack": PRODUCT.rack.model_copy(update={"face_width_mm": width_mm})})


def perfect(product=PRODUCT, step=0.02, facet_size_mm=None, **options):
    """The perfect rack over two pitches; K per whole flank unless a facet is given."""
    s = np.arange(-P_T, P_T, step)
    kin = Kinematics(s * 0, s, np.ones(s.size, int), s * 360 / product.travel_per_rev_mm)
    model = MultibodyModel(product, facet_size_mm=facet_size_mm, **options)
    return s, model.predict(RackGeometry.perfect(product), kin)


def ptp(pred):
    return np.ptp(pred.yoke_position_um), np.ptp(pred.rack_roll_deg)


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    # (a) along the stroke, against the line-contact model of the rigid mesh's contact lines
    s, pred = perfect()
    flanks = MultibodyModel(PRODUCT).flanks()
    chord = PRODUCT.rack.face_width_mm / CHORD_FACET_MM
    lines = perfect_contact_lines(PRODUCT, flanks, s, K_SEED)
    stiff_lines = perfect_contact_lines(PRODUCT, flanks, s, chord * K_SEED)
    _, stiff = perfect(facet_size_mm=CHORD_FACET_MM)
    length = lines.length_mm.sum(axis=1)
    for col, (channel, line_model, stiff_model, stiff_mb, unit) in enumerate((
            (pred.yoke_position_um, lines.yoke_um, stiff_lines.yoke_um, stiff.yoke_position_um,
             "yoke travel about its mean (µm)"),
            (pred.rack_roll_deg, lines.roll_deg, stiff_lines.roll_deg, stiff.rack_roll_deg, "rack roll (deg)"))):
        ax = axes[0, col]
        ax.plot(s, channel - channel.mean(), "C0", label="multibody, seed K per flank")
        ax.plot(s, line_model - line_model.mean(), "C0--", lw=1, label="line-contact model, same K")
        ax.plot(s, 100 * (stiff_mb - stiff_mb.mean()), "C1",
                label="multibody, K per node of chord facets (default), × 100")
        ax.plot(s, 100 * (stiff_model - stiff_model.mean()), "C1--", lw=1, label="line-contact model, same K, × 100")
        ax.set_ylabel(unit)
        ax.set_xlabel("rack position s (mm)")
        ax.grid(alpha=0.3)
    twin = axes[0, 0].twinx()
    twin.plot(s, length, "C2", lw=0.8)
    twin.set_ylabel("contact-line length, both sides (mm)", color="C2")
    axes[0, 0].set_title("perfect rack: yoke ripple = contact-line length variation", fontsize=10)
    axes[0, 1].set_title("perfect rack: roll ripple = the lines' moment", fontsize=10)
    axes[0, 1].legend(fontsize=7)
    print(f"contact-line length {length.mean():.2f} mm, p-p {np.ptp(length):.2f} mm; line model at seed K: "
          f"yoke p-p {np.ptp(lines.yoke_um):.4f} µm, roll p-p {np.ptp(lines.roll_deg):.3g} deg; "
          f"multibody / line model at seed K {np.ptp(pred.yoke_position_um) / np.ptp(lines.yoke_um):.2f}, "
          f"{np.ptp(pred.rack_roll_deg) / np.ptp(lines.roll_deg):.2f}; on chord facets "
          f"{np.ptp(stiff.yoke_position_um) / np.ptp(stiff_lines.yoke_um):.3f}, "
          f"{np.ptp(stiff.rack_roll_deg) / np.ptp(stiff_lines.roll_deg):.3f}")

    # (b) peak-to-peak against the flank stiffness, and the node count
    ax = axes[1, 0]
    factors = [0.5, 1, 2, 5, 10, 22, 50, 100, chord]
    by_k = np.array([ptp(perfect(stiffness_N_per_mm=K_SEED * f)[1]) for f in factors])
    nodes = [2, 4, 8, 16]
    by_nodes = np.array([ptp(perfect(nodes=n)[1]) for n in nodes])
    ax.loglog(factors, by_k[:, 0], "C0o-", label="yoke p-p (µm) vs flank K / seed K")
    ax.loglog(factors, by_k[:, 1] * 1e3, "C1o-", label="roll p-p (1e-3 deg)")
    ax.axhline(0.1, color="C0", lw=0.8, ls="--")
    ax.axhline(0.1, color="C1", lw=0.8, ls="-.")
    ax.axvline(chord, color="0.5", lw=0.8)
    ax.text(chord * 0.55, 2.0, "chord facets\n(default)", fontsize=8)
    ax.axvline(22, color="0.5", lw=0.8, ls=":")
    ax.text(13, 2.0, "1 mm", fontsize=8)
    ax.text(0.55, 0.11, "limits: 0.1 µm, 1e-4 deg", fontsize=8)
    ax.set_xlabel("flank stiffness / seed K  (K b / h: K per node of facets h)")
    ax.set_title("p-p falls as 1/K; the Gauss nodes do not move it", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    for n, (y, r) in zip(nodes, by_nodes):
        print(f"nodes {n}: yoke p-p {y:.4f} µm, roll p-p {r:.3g} deg")
    for f, (y, r) in zip(factors, by_k):
        print(f"K x{f:.0f}: yoke p-p {y:.4f} µm ({y * f:.3f} µm x K/K_seed), roll p-p {r:.3g} deg")

    # (c) peak-to-peak against the overlap ratio
    ax = axes[1, 1]
    widths = np.arange(12.0, 31.0, 1.0)
    widths = np.sort(np.r_[widths, AXIAL_PITCH, 2 * AXIAL_PITCH])
    by_width = np.array([ptp(perfect(with_face_width(b), step=0.05)[1]) for b in widths])
    ratio = widths / AXIAL_PITCH
    ax.plot(ratio, by_width[:, 0], "C0o-", label="yoke p-p (µm)")
    ax.plot(ratio, by_width[:, 1] * 1e3, "C1o-", label="roll p-p (1e-3 deg)")
    ax.axvline(PRODUCT.rack.face_width_mm / AXIAL_PITCH, color="0.5", lw=0.8)
    ax.text(PRODUCT.rack.face_width_mm / AXIAL_PITCH + 0.02, 0.9 * by_width.max(), "RP7-M20 (22 mm)", fontsize=8)
    ax.axhline(0.1, color="C0", lw=0.8, ls="--")
    ax.set_xlabel("overlap ratio ε_β = face width / axial pitch (seed K per flank)")
    ax.set_title("the yoke ripple vanishes at whole ε_β, the roll does not", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    for b, (y, r) in zip(widths, by_width):
        print(f"face {b:.2f} mm (ε_β {b / AXIAL_PITCH:.3f}): yoke p-p {y:.4f} µm, roll p-p {r:.3g} deg")
    fig.tight_layout()
    fig.savefig(Path(__file__).with_suffix(".png"), dpi=90)


if __name__ == "__main__":
    main()
