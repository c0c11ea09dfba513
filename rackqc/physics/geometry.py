"""The rack as the models see it: per-tooth-space arrays from one CMM report."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import pandas as pd

from rackqc.domain.product import Product
from rackqc.domain.records import UNUSABLE_ATTRIBUTES

#: CMM kinds the models read, and the RackGeometry field each fills.
_FIELDS = {
    "POS": "position_mm",
    "HELIX_L": "helix_l_deg",
    "HELIX_R": "helix_r_deg",
    "PRESS_L": "press_l_deg",
    "PRESS_R": "press_r_deg",
    "PITCH": "pitch_um",
}


@dataclass(frozen=True)
class RackGeometry:
    """Measured geometry of one rack, one array element per tooth space (01..N).

    Angles in deg, positions in mm, pitch deviation in µm (``pitch_um[0]`` is 0:
    space 01 has no predecessor), over-ball deviation (actual - nominal) in mm.
    A value the CMM did not deliver (missing, or attribute 129/255/256) is NaN.
    """

    position_mm: np.ndarray
    helix_l_deg: np.ndarray
    helix_r_deg: np.ndarray
    press_l_deg: np.ndarray
    press_r_deg: np.ndarray
    pitch_um: np.ndarray
    overball_dev_mm: np.ndarray

    @property
    def n_spaces(self) -> int:
        return len(self.position_mm)

    @classmethod
    def perfect(cls, product: Product) -> "RackGeometry":
        """The drawing's rack: nominal angles, zero deviations, spaces centred on y = 0."""
        n = product.rack.tooth_spaces
        pos = (np.arange(n) - (n - 1) / 2) * product.transverse_pitch_mm
        beta = np.full(n, product.rack.helix_angle_deg)
        alpha = np.full(n, product.rack.normal_pressure_angle_deg)
        zero = np.zeros(n)
        return cls(pos, beta, beta.copy(), alpha, alpha.copy(), zero, zero.copy())

    @classmethod
    def from_cmm(cls, values: pd.DataFrame, product: Product) -> "RackGeometry":
        """Build from one rack's rows of the long CMM table (``records.CMM_COLUMNS``).

        Spaces are those of the product (1..tooth_spaces); unusable values become NaN.
        """
        return cls.stacked_from_cmm(values.assign(report_id=0), product, report_ids=[0])[1].row(0)

    @classmethod
    def stacked_from_cmm(cls, values: pd.DataFrame, product: Product,
                         report_ids=None) -> tuple[np.ndarray, "RackGeometry"]:
        """Many reports' racks in one pass: (report ids, sorted; fields (n_reports, n_spaces)).

        values: rows of the long CMM table with a ``report_id`` column, any number of reports;
        report_ids: the reports wanted (default: those in ``values``); one without rows is all NaN.
        """
        n = product.rack.tooth_spaces
        of_row = values["report_id"].to_numpy()
        ids = np.unique(of_row if report_ids is None else np.asarray(report_ids))
        row = np.minimum(np.searchsorted(ids, of_row), max(len(ids) - 1, 0))
        space = values["space"].to_numpy(int)
        kind = values["kind"].to_numpy(object)
        inside = (space >= 1) & (space <= n) & (ids[row] == of_row if len(ids) else False)
        usable = inside & ~values["attribute"].isin(UNUSABLE_ATTRIBUTES).to_numpy()

        def grid(name: str, column: str, rows: np.ndarray) -> np.ndarray:
            out = np.full((len(ids), n), np.nan)
            pick = rows & (kind == name)
            out[row[pick], space[pick] - 1] = values[column].to_numpy(float)[pick]
            return out

        arrays = {field: grid(name, "value", usable) for name, field in _FIELDS.items()}
        arrays["pitch_um"][:, 0] = 0.0
        arrays["overball_dev_mm"] = grid("OVERBALL", "value", usable) - grid("OVERBALL", "nominal", inside)
        return ids, cls(**arrays)

    def row(self, i: int) -> "RackGeometry":
        """Rack ``i`` of a stacked RackGeometry."""
        return RackGeometry(*(getattr(self, f.name)[i] for f in fields(self)))

    def with_changes(self, **arrays: np.ndarray) -> "RackGeometry":
        return replace(self, **arrays)

    def missing_spaces(self) -> list[int]:
        """Space numbers (1-based) with any NaN the models need."""
        stacked = np.vstack([getattr(self, f) for f in (*_FIELDS.values(), "overball_dev_mm")])
        return [int(j) + 1 for j in np.flatnonzero(np.isnan(stacked).any(axis=0))]


