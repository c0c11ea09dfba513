"""The seed benchmark's trade-off: reading K per node of facets of size h (docs/models.md,
"Seed benchmark: the perfect rack").

    python benchmarks/bench_multibody_facets.py [--facets 22,1,0.5,0.15]

For each facet size (22 mm, RP7-M20's face width, is one node per flank; 0.15 mm, the chord
facet, is the default) it prints what the issue's multibody limits see at once: the perfect
rack's yoke and roll ripple (limits 0.1 µm and 1e-4 deg peak-to-peak, one mesh cycle), the
lead error's yoke and roll against eq. 16 (HELIX_R_07 = 26.02°, limit ±20 %), the largest
change of the single-error signatures (helix, pitch, over-ball; yoke and roll, relative to
their peak) from 2 to 4 Gauss nodes per loaded interval and from 4 to 8 (limit 2 %: the face
itself is not sampled, flank_line), and the CPU time of one rack-drive run with a
production rack at 2, 4 and 8 nodes (limit 0.1 s on one core, issue 15; issue 3 allowed 1 s). The single-error racks are
those of tests/physics/test_multibody.py.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402
from bench_multibody import PRODUCT_FILE, TARGET_S, best_time, production_rack  # noqa: E402

from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import read_product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.physics.multibody import MultibodyModel

PRODUCT = read_product(PRODUCT_FILE)
PERFECT = RackGeometry.perfect(PRODUCT)
P_T = PRODUCT.transverse_pitch_mm


def _kin(s):
    return Kinematics(s * 0, s, np.ones(s.size, int), s * 360 / PRODUCT.travel_per_rev_mm)


def _one(field, space, value):
    values = getattr(PERFECT, field).copy()
    values[space - 1] = value
    return PERFECT.with_changes(**{field: values})


#: name -> (rack, first and last space whose neighbourhood holds the signature), as the tests have them.
SINGLE = {"helix": (_one("helix_r_deg", 7, 26.02), 7, 7), "pitch": (_one("pitch_um", 10, 8.0), 9, 10),
          "overball": (_one("overball_dev_mm", 13, 0.005), 13, 13)}


def _window(name):
    """Rack positions within two pitches of the error's spaces, 0.05 mm apart."""
    _, first, last = SINGLE[name]
    return _kin(np.arange(PERFECT.position_mm[first - 1] - 2 * P_T, PERFECT.position_mm[last - 1] + 2 * P_T, 0.05))


def _peak(values):
    return values[np.argmax(np.abs(values))]


def signatures(facet, nodes):
    """Yoke (µm) and roll (deg) signatures of the single-error racks, over ±2 pitches."""
    model = MultibodyModel(PRODUCT, nodes=nodes, facet_size_mm=facet)
    out = {}
    for name, (rack, _, _) in SINGLE.items():
        kin = _window(name)
        a, b = model.predict(rack, kin), model.predict(PERFECT, kin)
        out[name] = (a.yoke_position_um - b.yoke_position_um, a.rack_roll_deg - b.rack_roll_deg)
    return out


def worst_change(coarse, fine):
    return max(np.abs(c - f).max() / np.abs(f).max() for name in fine for c, f in zip(coarse[name], fine[name]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--facets", default="22,1,0.5,0.15")
    args = parser.parse_args()
    s = np.arange(-P_T / 2, P_T / 2, 0.02)
    analytical = AnalyticalModel(PRODUCT)
    # The run bench_multibody.py times: both strokes, ±75 mm, 0.1 mm steps.
    rack, run = production_rack(PRODUCT), Kinematics.rack_drive(PRODUCT, stroke_mm=75.0, speed_mm_s=10.0,
                                                                rate_hz=100.0)
    print("facet mm | flank K / seed K | ripple yoke um, roll deg | lead yoke, roll / eq.16 | "
          "change 2->4, 4->8 nodes | CPU s per run at 2, 4, 8 nodes")
    for facet in (float(f) for f in args.facets.split(",")):
        facet_arg = None if math.isclose(facet, PRODUCT.rack.face_width_mm) else facet
        model = MultibodyModel(PRODUCT, facet_size_mm=facet_arg)
        ripple = model.predict(PERFECT, _kin(s))
        helix_rack, kin = SINGLE["helix"][0], _window("helix")
        mb = [model.predict(r, kin) for r in (helix_rack, PERFECT)]
        an = analytical.predict(helix_rack, kin)
        lead = (_peak(mb[0].yoke_position_um - mb[1].yoke_position_um) / _peak(an.yoke_position_um),
                _peak(mb[0].rack_roll_deg - mb[1].rack_roll_deg) / _peak(an.rack_roll_deg))
        sig = {n: signatures(facet_arg, n) for n in (2, 4, 8)}
        changes = worst_change(sig[2], sig[4]), worst_change(sig[4], sig[8])
        cost = [best_time(lambda n=n: MultibodyModel(PRODUCT, nodes=n, facet_size_mm=facet_arg).predict(rack, run),
                          1)[0] for n in (2, 4, 8)]
        print(f"{facet:8.2f} | {model.flank_stiffness_N_per_mm / model.stiffness_N_per_mm:16.0f} | "
              f"{np.ptp(ripple.yoke_position_um):.4f}, {np.ptp(ripple.rack_roll_deg):.2e} | "
              f"{lead[0]:.2f}, {lead[1]:.2f} | {100 * changes[0]:.3f} %, {100 * changes[1]:.4f} % | "
              + ", ".join(f"{c:.2f}" for c in cost) + f" (target {TARGET_S} s)", flush=True)


if __name__ == "__main__":
    main()
