"""A stored CMM report's values as the models read them: one query, for every stage that needs it."""

from __future__ import annotations

import pandas as pd
from sqlalchemy import select

from rackqc.db import models

#: The CMM value columns a rack's geometry is built from (rackqc.physics.geometry.RackGeometry.from_cmm).
GEOMETRY_COLUMNS = ("kind", "space", "value", "nominal", "attribute")


def geometry_values(conn, report_id: int) -> pd.DataFrame:
    """The report's values in :data:`GEOMETRY_COLUMNS`; ``conn`` a Connection or a Session."""
    CV = models.CmmValue
    rows = conn.execute(select(*(getattr(CV, c) for c in GEOMETRY_COLUMNS)).where(CV.report_id == report_id))
    return pd.DataFrame(rows.all(), columns=list(GEOMETRY_COLUMNS))
