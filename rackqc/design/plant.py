"""What the store says about a product's plant: its measured racks, its bench residual, its judged gear sets.

Read through the read side (:mod:`rackqc.read.queries`), read-only. The racks
are the CMM reports the quality stage judged the bench-tested gear sets from
(the report measured before the bench run, as compute chooses it), so the
scatter fitted and the yield stored describe the same gear sets.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import timedelta

import numpy as np
import pandas as pd
from sqlalchemy import Connection

from rackqc.design.judge import FUNCTIONAL, RESIDUAL_COLUMNS
from rackqc.domain.product import Product
from rackqc.physics.geometry import RackGeometry
from rackqc.read import queries

#: "Last month" of the what-if: the days up to the latest bench day in the store.
LAST_MONTH = timedelta(days=30)
IN_CHUNK = 500


class NoPlantData(LookupError):
    """The store cannot give what a tolerance run needs; the message says what is missing."""


@dataclass(frozen=True, eq=False)
class PlantData:
    """A product's judged gear sets and their racks, from the store."""

    product: Product
    gear_sets: pd.DataFrame        # queries.judged_gear_sets
    racks: RackGeometry            # stacked, one row per gear set with a report, in ``report_ids`` order
    report_ids: np.ndarray
    residual: np.ndarray           # (n, 6) bench minus model of each rack's gear set (bench_residual), same rows

    def stored_yield(self) -> dict:
        """The quality stage's verdict on the plant's measured gear sets: passed / judged, where judged
        are the gear sets whose four functional checks are all known (pass or fail) and passed those
        with four passes."""
        return stored_yield(self.gear_sets)

    def last_month(self) -> pd.DataFrame:
        """The gear sets tested in the :data:`LAST_MONTH` up to the store's latest bench day."""
        frame = self.gear_sets
        if frame.empty:
            return frame
        latest = max(frame["tested_on"])
        return frame[[d > latest - LAST_MONTH for d in frame["tested_on"]]]


def stored_yield(gear_sets: pd.DataFrame) -> dict:
    """See :meth:`PlantData.stored_yield`; a fail counts as judged even beside an unknown."""
    status = gear_sets[list(FUNCTIONAL)]
    failed = (status == "fail").any(axis=1)
    passed = (status == "pass").all(axis=1)
    judged = int((failed | passed).sum())
    return {"gear_sets": len(gear_sets), "judged": judged, "passed": int(passed.sum()),
            "failed": int(failed.sum()), "yield": float(passed.sum() / judged) if judged else None}


def bench_residual(flags: pd.DataFrame, rack_serials: list[str]) -> np.ndarray:
    """Per rack of ``rack_serials``, what its gear set's bench showed beyond the model on each checked
    quantity: measured minus predicted, (n, 6) in :data:`judge.RESIDUAL_COLUMNS` order, canonical
    units; a row of NaN where a flag of either source is unknown. flags: :func:`queries.flag_values`."""
    out = np.full((len(rack_serials), len(RESIDUAL_COLUMNS)), np.nan)
    if flags.empty:
        return out
    wide = flags.pivot_table(index="rack_serial", columns=["check_name", "source"],
                             values=["value", "value_lo", "value_hi"], aggfunc="first").reindex(rack_serials)
    for j, (check, part) in enumerate(RESIDUAL_COLUMNS):
        field = "value" if part is None else ("value_lo", "value_hi")[part]
        pair = [(field, check, source) for source in ("measured", "predicted")]
        if all(c in wide.columns for c in pair):
            out[:, j] = wide[pair[0]].to_numpy(float) - wide[pair[1]].to_numpy(float)
    out[~np.isfinite(out).all(axis=1)] = np.nan
    return out


def load_plant(conn: Connection, product_id: str) -> PlantData:
    """The product's judged gear sets, their racks and the bench residual; raises NoPlantData."""
    designs = queries.products(conn)
    if product_id not in designs:
        known = ", ".join(sorted(designs)) or "none"
        raise NoPlantData(f"product {product_id!r} is not in the store (products there: {known})")
    product = Product.model_validate(designs[product_id])
    gear_sets = queries.judged_gear_sets(conn, product_id)
    if gear_sets.empty:
        raise NoPlantData(f"product {product_id!r}: no gear set judged by the quality stage yet; "
                          "run `rackqc nightly INBOX` (or `rackqc quality`) first")
    ids = sorted({int(i) for i in gear_sets["cmm_report_id"].dropna()})
    if not ids:
        raise NoPlantData(f"product {product_id!r}: none of its judged gear sets has a CMM report")
    # A few hundred ids per IN (...): far below SQLite's limit on bound parameters.
    values = pd.concat([queries.cmm_values(conn, ids[i:i + IN_CHUNK]) for i in range(0, len(ids), IN_CHUNK)],
                       ignore_index=True)
    report_ids, racks = RackGeometry.stacked_from_cmm(values, product, report_ids=ids)
    rack_of = dict(zip(gear_sets["cmm_report_id"], gear_sets["rack_serial"]))
    residual = bench_residual(queries.flag_values(conn, product_id), [rack_of[int(r)] for r in report_ids])
    return PlantData(product, gear_sets, racks, report_ids, residual)
