"""One gear set as the pages show it: its runs, its rack, the models' predictions and its flags.

Predictions come from the compute stage's store (``predictions``, every model
version it ran) where they exist; the analytical model (milliseconds) is run
here where they do not, the multibody model on request (about a second per
6,000 samples, so pages run it in a background callback). The page of one gear set
judges its flags here, with rackqc.pipeline.quality's own functions, against every model
shown; the population pages read the quality stage's stored flags instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from typing import Mapping

import numpy as np
import pandas as pd
from sqlalchemy.orm import Session

from rackqc.domain.channels import MEASURED, series_column
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.compute.inputs import kinematics, plan_runs
from rackqc.pipeline.quality.deviations import rack_deviations
from rackqc.pipeline.quality.flags import CHECK_CHANNEL, Flag, functional_flags, gear_set_flags
from rackqc.pipeline.quality.iso1328 import rack_grades
from rackqc.read import queries
from rackqc.read.database import Store

#: Channels whose zero is arbitrary in every bench file (formats.md): a prediction is
#: shown shifted by one least-squares constant per file to meet the measurement.
FREE_ZERO = ("yoke_position", "rack_roll")
ANALYTICAL = "analytical"
MULTIBODY = "multibody"
WITH_EFFECTS = "analytical + effects"


class NotInStore(LookupError):
    """The serial names no gear set of the store; the message says so in words."""


@dataclass(frozen=True, eq=False)
class RunView:
    """One bench run: samples, motion, and per model its predicted channels.

    predictions: zeros aligned onto the measurement, for display and flags (:func:`align`).
    baselines: the same predictions with the model's own zero, what diagnosis fits effects to
    (an effect multiplying the baseline must not multiply a file's arbitrary zero too).
    """

    run_id: int
    test: str
    station: str
    operator: str
    started_at: datetime
    data: pd.DataFrame
    kinematics: Kinematics
    predictions: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    baselines: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def measured(self) -> dict[str, np.ndarray]:
        return {c: self.data[c].to_numpy(float) for c in CHECK_CHANNEL.values() if c in self.data}


@dataclass(frozen=True, eq=False)
class GearSetView:
    info: dict
    product: Product
    report: dict
    cmm: pd.DataFrame
    rack: RackGeometry
    runs: dict[str, RunView]
    iso_class: float

    def flags(self, source: str = "measured") -> list[Flag]:
        """The gear set's verdicts from its measured runs, or from a model's predictions
        (``source`` = "predicted:<model>")."""
        per_run = []
        for run in self.runs.values():
            channels = run.measured()
            if source != "measured":
                # A prediction is judged on the checks the bench makes on that run, no others.
                predicted = run.predictions.get(source.removeprefix("predicted:"), {})
                channels = {c: predicted[c] for c in channels if c in predicted}
            channels = {**channels, "rack_position": run.kinematics.rack_position_mm,
                        "direction": run.kinematics.direction}
            per_run.append((channels, functional_flags(self.product, channels, source=source,
                                                        iso_class=self.iso_class)))
        return [flag for _, flag in gear_set_flags(per_run)]

    def model_error_um(self) -> float:
        """RMS of measured − analytical yoke travel on the rack-drive run, µm (NaN without one)."""
        run = self.runs.get("rack_drive")
        if run is None or "yoke_position" not in run.data:
            return math.nan
        diff = run.data["yoke_position"].to_numpy(float) - run.predictions[ANALYTICAL]["yoke_position"]
        return float(np.sqrt(np.nanmean((diff - np.nanmean(diff)) ** 2))) if np.isfinite(diff).any() else math.nan


def choose_report(reports: pd.DataFrame, report_id: int | None) -> pd.Series:
    """The CMM report the model reads: ``report_id``, chosen by the compute stage's rule
    (:func:`rackqc.pipeline.compute.inputs.plan_runs`: the latest measured before the run). A rack
    measured only after its test has none; it is shown with its first report."""
    ordered = reports.sort_values(["measured_at", "id"])
    chosen = ordered[ordered["id"] == report_id]
    return chosen.iloc[0] if not chosen.empty else ordered.iloc[0]


def report_ids(conn, serials: list[str]) -> dict[int, int | None]:
    """Bench run id -> the CMM report its prediction is made from."""
    with Session(bind=conn) as session:
        return {run.bench_run_id: run.cmm_report_id for run in plan_runs(session, serials)}


def align(measured: Mapping[str, np.ndarray], predicted: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Predictions with the channels of arbitrary zero shifted onto the measurement (one constant each)."""
    out = dict(predicted)
    for channel in FREE_ZERO:
        if channel in measured and channel in predicted:
            diff = np.asarray(measured[channel], float) - np.asarray(predicted[channel], float)
            if np.isfinite(diff).any():
                out[channel] = np.asarray(predicted[channel], float) + float(np.nanmean(diff))
    return out


def analytical(product: Product, rack: RackGeometry, kin: Kinematics) -> dict[str, np.ndarray]:
    return AnalyticalModel(product).predict(rack, kin).channels()


def multibody(product: Product, rack: RackGeometry, kin: Kinematics, test: str) -> dict[str, np.ndarray]:
    from rackqc.physics.multibody import MultibodyModel

    return MultibodyModel(product).predict(rack, kin, drive=test).channels()


def iso_class(product: Product, rack: RackGeometry) -> float:
    return float(rack_grades(product, rack_deviations(product, rack)).overall)


def build_view(info: dict, product: Product, reports: pd.DataFrame, values: pd.DataFrame,
               runs: pd.DataFrame, read_run, report_of_run: dict[int, int | None],
               stored: pd.DataFrame | None = None) -> GearSetView:
    """Assemble a gear set from its rows (``read_run(series_path)`` reads one run's samples, or a
    stored prediction's); ``stored``: the compute stage's predictions of these runs, used where they
    exist, the analytical model computed here where they do not."""
    latest = runs.sort_values("started_at").groupby("test").tail(1)
    # The rack-drive run's report first: diagnosis and the gear-set plots read that run.
    ordered = sorted(latest.itertuples(), key=lambda r: r.test != "rack_drive")
    report = choose_report(reports, report_of_run.get(int(ordered[0].id)) if ordered else None)
    cmm = values[values["report_id"] == report["id"]]
    rack = RackGeometry.from_cmm(cmm, product)
    views = {}
    for row in latest.itertuples():
        data = read_run(row.series_path)
        kin = kinematics(data)
        view = RunView(int(row.id), row.test, row.station, row.operator, row.started_at, data, kin)
        mine = stored[(stored["bench_run_id"] == row.id) & (stored["status"] == "ok")] if stored is not None else ()
        for p in getattr(mine, "itertuples", lambda: ())():
            frame = read_run(p.series_path)
            view.baselines[p.version] = {c: frame[c].to_numpy(float) for c in CHECK_CHANNEL.values() if c in frame}
            view.predictions[p.version] = align(view.measured(), view.baselines[p.version])
        if ANALYTICAL not in view.predictions:
            view.baselines[ANALYTICAL] = analytical(product, rack, kin)
            view.predictions[ANALYTICAL] = align(view.measured(), view.baselines[ANALYTICAL])
        views[row.test] = view
    return GearSetView(info, product, report.to_dict(), cmm, rack, dict(sorted(views.items(), reverse=True)),
                       iso_class(product, rack))


def _stored(store: Store, conn, run_ids: list[int]) -> pd.DataFrame | None:
    """Stored predictions of the runs, or None in a store the compute stage has not migrated yet."""
    if store.missing_tables(("predictions", "model_versions")):
        return None
    return queries.stored_predictions(conn, run_ids)


def load_gear_set(store: Store, serial: str) -> GearSetView:
    """The gear set ``serial`` with its analytical predictions; NotInStore with a readable message."""
    serial = (serial or "").strip()
    if not serial:
        raise NotInStore("Type a gear-set serial, e.g. GS26-00001, or pick one in the Overview table.")
    with store.connect() as conn:
        info = queries.gear_set(conn, serial)
        if info is None:
            hint = "" if queries.is_serial_text(serial) else \
                " (serials are letters, digits, '-', '_' and '.')"
            raise NotInStore(f"No gear set '{serial}' in the store{hint}. "
                             "Search the Overview table for the right serial.")
        reports = queries.cmm_reports(conn, [info["rack_serial"]])
        runs = queries.bench_runs(conn, [serial])
        values = queries.cmm_values(conn, reports["id"].tolist())
        stored = _stored(store, conn, runs["id"].tolist())
        chosen = report_ids(conn, [serial])
    products = store.products()
    if reports.empty or runs.empty or info["product_id"] not in products:
        missing = [what for what, ok in (("CMM report", not reports.empty), ("bench run", not runs.empty),
                                         ("product file", info["product_id"] in products)) if not ok]
        raise NotInStore(f"Gear set '{serial}' is in the store but has no {' and no '.join(missing)} yet.")
    return build_view(info, products[info["product_id"]], reports, values, runs, store.series.read_run, chosen,
                      stored)


def load_many(store: Store, serials: list[str]) -> list[GearSetView]:
    """Several gear sets in a few queries (a night's production, a statistics selection).

    Only the analytical prediction, computed here: it is the stored baseline's model, and two
    milliseconds of numpy cost less than reading its Parquet file back.
    """
    with store.connect() as conn:
        runs = queries.latest_runs(conn, serials)
        reports = queries.cmm_reports(conn, runs["rack_serial"].unique().tolist())
        values = queries.cmm_values(conn, reports["id"].tolist())
        chosen = report_ids(conn, serials)
    products = store.products()
    views = []
    for serial, mine in runs.groupby("gear_set_serial", sort=False):
        first = mine.iloc[0]
        racks = reports[reports["rack_serial"] == first["rack_serial"]]
        if racks.empty or first["product_id"] not in products:
            continue
        info = {"serial": serial, "rack_serial": first["rack_serial"], "product_id": first["product_id"]}
        views.append(build_view(info, products[first["product_id"]], racks,
                                values[values["report_id"].isin(racks["id"])], mine, store.series.read_run, chosen))
    return views


def load_selection(store: Store, filters: queries.Filters, limit: int) -> tuple[list[GearSetView], int]:
    """The latest tested ``limit`` gear sets matching ``filters``, and how many match in all."""
    with store.connect() as conn:
        serials, total = queries.latest_gear_sets(conn, filters, limit)
    return load_many(store, serials), total


def run_frame(run: RunView) -> pd.DataFrame:
    """The run as the figures take it: motion columns and ``<source>:<channel>`` per source."""
    columns = {c: run.data[c].to_numpy() for c in ("time", "rack_position", "pinion_angle", "direction")
               if c in run.data}
    for channel, values in run.measured().items():
        columns[series_column(MEASURED, channel)] = values
        for source, predicted in run.predictions.items():
            if channel in predicted:
                columns[series_column(source, channel)] = predicted[channel]
    return pd.DataFrame(columns)
