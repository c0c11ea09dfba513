"""Makes multibody_production_roll.png for docs/models.md, "Roll on production racks".

    pip install -e .[docs] && python docs/img/multibody_production_roll.py

Eight racks of RP7-M20 with production CMM scatter (rackqc.sample_data.racks.scattered_rack,
seeds 0-7): the analytical model's roll (eq. 12-14) against the multibody model's, laid out
as the seed's Figures 17-18 compare them (yoke travel and roll along the stroke), and taken
apart: which part of the multibody roll comes from which CMM value, whether any of it is
numerical (Gauss nodes, Newton tolerance and start, stroke step), and how the narrow spikes
depend on the mesh stiffness. Prints every figure docs/models.md quotes.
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
from rackqc.sample_data.racks import SPACE_SCATTER, scattered_rack

ROOT = Path(__file__).parents[2]
PRODUCT = read_product(ROOT / "tests" / "data" / "products" / "RP7-M20.toml")
PERFECT = RackGeometry.perfect(PRODUCT)
SEEDS = range(8)
SHOWN = 6                                   # the rack with the largest spike
#: Which CMM values carry the scatter in each part of the decomposition.
PARTS = {"helix only (eq. 15's input)": ("HELIX",), "pitch + over-ball only": ("PITCH", "OVERBALL"),
         "pressure angle only": ("PRESS",)}


def kinematics(s_mm: np.ndarray) -> Kinematics:
    return Kinematics(np.arange(s_mm.size) * 0.01, s_mm, np.ones(s_mm.size, int),
                      s_mm * 360 / PRODUCT.travel_per_rev_mm)


def rack(seed: int, kinds=tuple(SPACE_SCATTER)) -> RackGeometry:
    """Production rack ``seed`` with the scatter of ``kinds`` only (the same draws either way)."""
    sigma = {k: (v if k in kinds else 0.0) for k, v in SPACE_SCATTER.items()}
    return scattered_rack(PRODUCT, np.random.default_rng(seed), sigma)


def ptp(values: np.ndarray) -> float:
    return float(np.nanmax(values) - np.nanmin(values))


def main() -> None:
    analytical = AnalyticalModel(PRODUCT)
    stiff = MultibodyModel(PRODUCT)
    compliant = MultibodyModel(PRODUCT, facet_size_mm=None)
    cold = MultibodyModel(PRODUCT, warm_strides=(1,))            # every position from the analytical start
    s = np.arange(-60.0, 60.0, 0.1)
    kin = kinematics(s)
    perfect = {m: m.predict(PERFECT, kin).rack_roll_deg for m in (stiff, compliant)}
    print("seed: roll p-p analytical, multibody default (ratio), K per flank (ratio); RMS of the"
          " default's difference after one offset; p-p of the parts (default, less the perfect rack);"
          " positions whose roll depends on Newton's start by > 1e-4 deg")
    for seed in SEEDS:
        full = rack(seed)
        a = analytical.predict(full, kin).rack_roll_deg
        m, f = stiff.predict(full, kin).rack_roll_deg, compliant.predict(full, kin).rack_roll_deg
        d = m - a - np.nanmean(m - a)
        parts = [ptp(stiff.predict(rack(seed, kinds), kin).rack_roll_deg - perfect[stiff]) for kinds in PARTS.values()]
        moved = int((np.abs(cold.predict(full, kin).rack_roll_deg - m) > 1e-4).sum())
        print(f"  {seed}: {ptp(a):.4f}°, {ptp(m):.4f}° ({ptp(m) / ptp(a):.2f}), {ptp(f):.4f}° ({ptp(f) / ptp(a):.2f});"
              f" RMS {np.sqrt(np.nanmean(d ** 2)):.4f}°; parts " + ", ".join(f"{p:.4f}°" for p in parts)
              + f"; {moved}/{s.size}")

    shown = rack(SHOWN)
    roll = stiff.predict(shown, kin).rack_roll_deg
    spike = s[np.nanargmax(np.abs(np.diff(roll)))]
    fine = np.arange(spike - 0.6, spike + 0.6, 0.005)
    fk = kinematics(fine)
    readings = {"default: K per node of 0.15 mm facets (147 K)": stiff,
                "K per node of 1 mm facets (22 K)": MultibodyModel(PRODUCT, facet_size_mm=1.0),
                "seed K per whole flank": compliant,
                "K per whole flank / 10 (teeth that bend)": MultibodyModel(PRODUCT, facet_size_mm=None,
                                                                              stiffness_N_per_mm=3.45e5)}
    print(f"rack {SHOWN}, steepest roll change near s = {spike:.1f} mm, at 5 µm steps:")
    zoom = {}
    for label, model in readings.items():
        zoom[label] = model.predict(shown, fk).rack_roll_deg
        slope = np.nanmax(np.abs(np.diff(zoom[label]))) / 0.005
        print(f"  {label}: steepest {slope:.3f} deg/mm, p-p over the stroke {ptp(model.predict(shown, kin).rack_roll_deg):.4f}°")
    reference = stiff.predict(shown, kin).rack_roll_deg
    for label, model in (("8 Gauss nodes", MultibodyModel(PRODUCT, nodes=8)),
                         ("tolerance 1e-9", MultibodyModel(PRODUCT, tolerance=1e-9, max_iterations=80))):
        print(f"  numerics, {label}: roll moves by at most {np.nanmax(np.abs(model.predict(shown, kin).rack_roll_deg - reference)):.1e}°")
    at_fine = stiff.predict(shown, kinematics(np.arange(-60.0, 60.0, 0.02))).rack_roll_deg
    print(f"  stroke step 0.02 mm instead of 0.1 mm: p-p {ptp(at_fine):.4f}° against {ptp(reference):.4f}°")
    y = PERFECT.position_mm
    j = int(np.argmin(np.abs(y - spike)))
    print(f"  nearest spaces {j:02d}-{j + 2:02d}: pitch {np.round(shown.pitch_um[j - 1:j + 2], 1)} µm, "
          f"over-ball {np.round(shown.overball_dev_mm[j - 1:j + 2] * 1000, 1)} µm")
    print("  which flanks carry the rack across the spike (space and flank: N):")
    across = spike + np.array([-0.5, -0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2, 0.5])
    run = stiff.solve(shown, kinematics(across))
    reference = y.size // 2                  # the space that holds pinion tooth 0 at θ = 0
    for k, s_k in enumerate(across):
        loads = []
        for tooth, side in zip(*np.nonzero(run.tooth_force_N[k] > 1.0)):
            space = min((i for i in range(y.size) if (i - reference) % PRODUCT.pinion.teeth == tooth),
                        key=lambda i: abs(y[i] - s_k))
            loads.append(f"{space + 1:02d}{'LR'[side]} {run.tooth_force_N[k, tooth, side]:.0f}")
        print(f"    s {s_k:7.2f} mm: roll {run.prediction.rack_roll_deg[k]:+.4f}°, yoke "
              f"{run.prediction.yoke_position_um[k]:5.2f} µm; " + ", ".join(loads))

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    an = analytical.predict(shown, kin)
    runs = {"multibody, default (stiff)": stiff.predict(shown, kin), "multibody, seed K per flank": compliant.predict(shown, kin)}
    for col, (channel, unit) in enumerate((("yoke_position_um", "yoke travel (µm)"), ("rack_roll_deg", "rack roll (deg)"))):
        ax = axes[0, col]
        ax.plot(s, getattr(an, channel), "k--", lw=1.2, label="analytical (eq. 16 / eq. 12-14)")
        for (label, run), colour in zip(runs.items(), ("C1", "C0")):
            values = getattr(run.prediction if hasattr(run, "prediction") else run, channel)
            ax.plot(s, values - np.nanmean(values) + np.nanmean(getattr(an, channel)), colour, lw=0.9, label=label)
        ax.set_title(f"production rack {SHOWN}: {unit.split(' (')[0]}, as seed Figs. 17-18 compare them", fontsize=10)
        ax.set_ylabel(unit)
        ax.set_xlabel("rack position s (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[1, 0]
    ax.plot(s, an.rack_roll_deg, "k--", lw=1.2, label="analytical (helix difference only)")
    for (label, kinds), colour in zip(PARTS.items(), ("C2", "C3", "C4")):
        ax.plot(s, stiff.predict(rack(SHOWN, kinds), kin).rack_roll_deg - perfect[stiff], colour, lw=0.9,
                label=f"multibody, {label}")
    ax.set_title("default's roll, one kind of CMM scatter at a time", fontsize=10)
    ax.set_ylabel("rack roll (deg)")
    ax.set_xlabel("rack position s (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    for (label, values), colour in zip(zoom.items(), ("C1", "C5", "C0", "C9")):
        ax.plot(fine, values - np.nanmean(values), colour, lw=1.0, label=label)
    ax.set_title("the steepest spike at 5 µm steps, four mesh stiffnesses", fontsize=10)
    ax.set_ylabel("rack roll about its mean here (deg)")
    ax.set_xlabel("rack position s (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(Path(__file__).with_suffix(".png"), dpi=90)


if __name__ == "__main__":
    main()
