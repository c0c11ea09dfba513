"""Makes multibody_single_errors.png for docs/models.md, "Multibody model".

    pip install -e .[docs] && python docs/img/multibody_single_errors.py

Single-error racks of RP7-M20: yoke travel and rack roll along the stroke,
analytical model (seed eq. 15-16) against the multibody model with the seed's K
per whole flank and per node of chord facets (the default, 147 times stiffer);
plus the perfect rack (seed §4.4).
Multibody curves are the signature: rack with the error minus perfect rack.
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

ROOT = Path(__file__).parents[2]
PRODUCT = read_product(ROOT / "tests" / "data" / "products" / "RP7-M20.toml")
PERFECT = RackGeometry.perfect(PRODUCT)
Y, P_T = PERFECT.position_mm, PRODUCT.transverse_pitch_mm


def one(field, space, value):
    values = getattr(PERFECT, field).copy()
    values[space - 1] = value
    return PERFECT.with_changes(**{field: values})


def main() -> None:
    cases = [("HELIX_R_07 = 26.02°", one("helix_r_deg", 7, 26.02), 7, 7),
             ("PITCH_10 = +8 µm", one("pitch_um", 10, 8.0), 9, 10),
             ("OVERBALL_13 = +5 µm", one("overball_dev_mm", 13, 0.005), 13, 13)]
    analytical = AnalyticalModel(PRODUCT)
    models = {"multibody, seed K per flank": MultibodyModel(PRODUCT, facet_size_mm=None),
              "multibody, K per node of chord facets (default)": MultibodyModel(PRODUCT)}
    fig, axes = plt.subplots(len(cases) + 1, 2, figsize=(11, 11), sharex=False)
    for row, (title, rack, first, last) in enumerate(cases):
        s = np.arange(Y[first - 1] - 2 * P_T, Y[last - 1] + 2 * P_T, 0.05)
        kin = Kinematics(s * 0, s, np.ones(s.size, int), s)
        an = analytical.predict(rack, kin)
        axes[row, 0].plot(s, an.yoke_position_um, "k--", label="analytical (eq. 16)")
        axes[row, 1].plot(s, an.rack_roll_deg, "k--", label="analytical (eq. 12-14, roll.py sign)")
        for (label, model), colour in zip(models.items(), ("C0", "C1")):
            mb, ref = model.predict(rack, kin), model.predict(PERFECT, kin)
            axes[row, 0].plot(s, mb.yoke_position_um - ref.yoke_position_um, colour, label=label)
            axes[row, 1].plot(s, mb.rack_roll_deg - ref.rack_roll_deg, colour, label=label)
        for col, unit in enumerate(("yoke travel (µm)", "rack roll (deg)")):
            ax = axes[row, col]
            ax.set_title(f"{title}: {unit.split(' (')[0]}", fontsize=10)
            ax.set_ylabel(unit)
            for j in range(first - 2, last + 2):
                ax.axvline(Y[j - 1], color="0.85", lw=0.8, zorder=0)
            ax.grid(alpha=0.3)
    s = np.arange(-2 * P_T, 2 * P_T, 0.02)
    kin = Kinematics(s * 0, s, np.ones(s.size, int), s)
    for (label, model), colour in zip(models.items(), ("C0", "C1")):
        pred = model.predict(PERFECT, kin)
        axes[-1, 0].plot(s, pred.yoke_position_um - pred.yoke_position_um.mean(), colour, label=label)
        axes[-1, 1].plot(s, pred.rack_roll_deg, colour, label=label)
    axes[-1, 0].set_title("perfect rack (seed §4.4): yoke travel about its mean", fontsize=10)
    axes[-1, 1].set_title("perfect rack (seed §4.4): roll", fontsize=10)
    axes[-1, 0].set_ylabel("yoke travel (µm)")
    axes[-1, 1].set_ylabel("rack roll (deg)")
    for ax in axes[-1]:
        ax.set_xlabel("rack position s (mm); grey lines: tooth-space centres")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[0, 1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(__file__).with_suffix(".png"), dpi=90)


if __name__ == "__main__":
    main()
