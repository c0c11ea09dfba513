"""One gear set as the pages show it: its runs, its rack, the models' predictions and its flags.

What a stage stored is read, never recomputed: predictions from the compute stage's
store (``predictions`` and their Parquet files, every model version it ran), the
ISO 1328-1 class and the flags from the quality stage's tables. Only what is not
stored yet is computed here, and said so (:meth:`GearSetView.computed`): the
analytical model (milliseconds) for a run without a stored prediction, the class
and flags of a gear set the quality stage has not judged (with
rackqc.pipeline.quality's own functions), the multibody model on request (about a
second per 6,000 samples, so pages run it in a background callback).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property
from typing import Mapping

import numpy as np
import pandas as pd
from sqlalchemy.orm import Session

from rackqc.domain.channels import MEASURED, series_column
from rackqc.domain.channels import align_free_zero as align
from rackqc.domain.kinematics import Kinematics
from rackqc.domain.product import Product
from rackqc.physics.analytical import AnalyticalModel
from rackqc.physics.geometry import RackGeometry
from rackqc.pipeline.compute.inputs import plan_runs
from rackqc.pipeline.quality.deviations import rack_deviations
from rackqc.pipeline.quality.flags import CHECK_CHANNEL, Flag, functional_flags, gear_set_flags
from rackqc.pipeline.quality.iso1328 import rack_grades
from rackqc.read import queries
from rackqc.read.database import Store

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
    #: Models whose prediction of this run was computed here, not read from the store.
    computed: set[str] = field(default_factory=set)
    #: Each model's own prediction, before ``predictions`` shifted it onto the file's zero: what
    #: effects are fitted against (offsets are nuisance parameters of the fit, docs/diagnosis.md).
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
    #: The quality stage's ISO 1328-1 class of the report (NaN: stored as unknown; None: nothing stored).
    stored_iso_class: float | None = None
    #: The quality stage's flags of the gear set (queries.stored_flags; empty: not judged yet).
    stored_flags: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=queries.FLAG_COLUMNS))

    @cached_property
    def iso_class(self) -> float:
        """The rack's ISO 1328-1 class (12: worse than 11, NaN: unknown): the stored one, else graded here."""
        if self.stored_iso_class is not None:
            return self.stored_iso_class
        return iso_class(self.product, self.rack)

    def computed(self) -> list[str]:
        """What this view computed because no stage had stored it (empty: everything was read)."""
        out = [f"the {model} prediction of the {run.test.replace('_', ' ')} run"
               for run in self.runs.values() for model in sorted(run.computed)]
        out += ["the ISO 1328-1 class"] if self.stored_iso_class is None else []
        out += ["the quality flags"] if self.stored_flags.empty else []
        return out

    def judged(self, source: str = "measured") -> list[Flag]:
        """The quality stage's stored flags of ``source`` ("measured" or "predicted"), or where it
        stored none, the same checks judged here (:meth:`flags`; :meth:`computed` says so)."""
        stored = self.stored_flags[self.stored_flags["source"] == source]
        if not stored.empty:
            return [stored_flag(row) for row in stored.to_dict("records")]
        return self.flags(source if source == "measured" else f"predicted:{ANALYTICAL}")

    def verdict(self) -> str:
        """PASS, FAIL or UNKNOWN of the measured checks (:func:`verdict`)."""
        return verdict([f.status for f in self.judged()])

    def flags(self, source: str = "measured") -> list[Flag]:
        """The gear set's verdicts judged here from its measured runs, or from a model's predictions
        (``source`` = "predicted:<model>"); the pages show :meth:`judged`, the stored ones."""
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


def verdict(statuses) -> str:
    """A gear set fails if any check fails, is unknown if any is unknown or none was judged, else passes."""
    statuses = list(statuses)
    if "fail" in statuses:
        return "fail"
    return "unknown" if "unknown" in statuses or not statuses else "pass"


def stored_flag(row: Mapping) -> Flag:
    """A row of ``quality_flags`` as the :class:`Flag` the quality stage judged."""
    def number(x):
        return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)

    band = number(row["value_lo"]) is not None or number(row["value_hi"]) is not None
    value = (number(row["value_lo"]), number(row["value_hi"])) if band else number(row["value"])
    source = row["source"] if row["source"] == "measured" else f"predicted:{row.get('model_version') or ANALYTICAL}"
    return Flag(row["check_name"], row["status"], value, (number(row["limit_lo"]), number(row["limit_hi"])),
                row["unit"], source, row["reason"] or "")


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


def analytical(product: Product, rack: RackGeometry, kin: Kinematics) -> dict[str, np.ndarray]:
    return AnalyticalModel(product).predict(rack, kin).channels()


def multibody(product: Product, rack: RackGeometry, kin: Kinematics, test: str) -> dict[str, np.ndarray]:
    from rackqc.physics.multibody import MultibodyModel

    return MultibodyModel(product).predict(rack, kin, drive=test).channels()


def iso_class(product: Product, rack: RackGeometry) -> float:
    return float(rack_grades(product, rack_deviations(product, rack)).overall)


def build_view(info: dict, product: Product, reports: pd.DataFrame, values: pd.DataFrame,
               runs: pd.DataFrame, read_run, report_of_run: dict[int, int | None],
               stored: pd.DataFrame | None = None, quality: dict | None = None) -> GearSetView:
    """Assemble a gear set from its rows (``read_run(series_path)`` reads one run's samples, or a
    stored prediction's); ``stored``: the compute stage's predictions of these runs, used where they
    exist, the analytical model computed here where they do not; ``quality``: the quality stage's
    ``iso_class`` and ``flags`` of the gear set, where it stored them."""
    latest = runs.sort_values("started_at").groupby("test").tail(1)
    # The rack-drive run's report first: diagnosis and the gear-set plots read that run.
    ordered = sorted(latest.itertuples(), key=lambda r: r.test != "rack_drive")
    report = choose_report(reports, report_of_run.get(int(ordered[0].id)) if ordered else None)
    cmm = values[values["report_id"] == report["id"]]
    rack = RackGeometry.from_cmm(cmm, product)
    views = {}
    for row in latest.itertuples():
        data = read_run(row.series_path)
        kin = Kinematics.of_samples(data)
        view = RunView(int(row.id), row.test, row.station, row.operator, row.started_at, data, kin)
        mine = stored[(stored["bench_run_id"] == row.id) & (stored["status"] == "ok")] if stored is not None else ()
        for p in getattr(mine, "itertuples", lambda: ())():
            frame = read_run(p.series_path)
            view.baselines[p.version] = {c: frame[c].to_numpy(float) for c in CHECK_CHANNEL.values() if c in frame}
            view.predictions[p.version] = align(view.measured(), view.baselines[p.version])
        if ANALYTICAL not in view.predictions:
            view.baselines[ANALYTICAL] = analytical(product, rack, kin)
            view.predictions[ANALYTICAL] = align(view.measured(), view.baselines[ANALYTICAL])
            view.computed.add(ANALYTICAL)
        views[row.test] = view
    quality = quality or {}
    extra = {"stored_flags": quality["flags"]} if quality.get("flags") is not None else {}
    return GearSetView(info, product, report.to_dict(), cmm, rack, dict(sorted(views.items(), reverse=True)),
                       quality.get("iso_class"), **extra)


def _stored(store: Store, conn, run_ids: list[int]) -> pd.DataFrame | None:
    """Stored predictions of the runs, or None in a store the compute stage has not migrated yet."""
    if store.missing_tables(("predictions", "model_versions")):
        return None
    return queries.stored_predictions(conn, run_ids)


def stored_quality(conn, serials: list[str]) -> dict[str, dict]:
    """Serial -> the quality stage's ``iso_class`` (NaN: stored unknown) and ``flags`` of each judged
    gear set; a gear set it has not judged is left out."""
    flags = queries.stored_flags(conn, serials)
    classes = queries.stored_classes_of(conn, serials)
    out: dict[str, dict] = {}
    for serial, part in flags.groupby("gear_set_serial"):
        out[serial] = {"flags": part.reset_index(drop=True)}
    for serial, value in classes.items():
        out.setdefault(serial, {})["iso_class"] = math.nan if value is None else float(value)
    return out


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
        quality = stored_quality(conn, [serial]).get(serial)
    products = store.products()
    if reports.empty or runs.empty or info["product_id"] not in products:
        missing = [what for what, ok in (("CMM report", not reports.empty), ("bench run", not runs.empty),
                                         ("product file", info["product_id"] in products)) if not ok]
        raise NotInStore(f"Gear set '{serial}' is in the store but has no {' and no '.join(missing)} yet.")
    return build_view(info, products[info["product_id"]], reports, values, runs, store.series.read_run, chosen,
                      stored, quality)


def load_many(store: Store, serials: list[str]) -> list[GearSetView]:
    """Several gear sets in a few queries (a night's production, a statistics selection), each with
    its stored predictions and quality, as :func:`load_gear_set`."""
    with store.connect() as conn:
        runs = queries.latest_runs(conn, serials)
        reports = queries.cmm_reports(conn, runs["rack_serial"].unique().tolist())
        values = queries.cmm_values(conn, reports["id"].tolist())
        chosen = report_ids(conn, serials)
        stored = _stored(store, conn, runs["id"].tolist())
        quality = stored_quality(conn, serials)
    products = store.products()
    views = []
    for serial, mine in runs.groupby("gear_set_serial", sort=False):
        first = mine.iloc[0]
        racks = reports[reports["rack_serial"] == first["rack_serial"]]
        if racks.empty or first["product_id"] not in products:
            continue
        info = {"serial": serial, "rack_serial": first["rack_serial"], "product_id": first["product_id"]}
        views.append(build_view(info, products[first["product_id"]], racks,
                                values[values["report_id"].isin(racks["id"])], mine, store.series.read_run, chosen,
                                stored, quality.get(serial)))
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
