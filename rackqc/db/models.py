"""The SQL store: declarative SQLAlchemy 2 models.

Every schema change is an Alembic migration (``rackqc/db/migrations``); constraint
names follow ``NAMING_CONVENTION`` so migrations are the same on SQLite and
PostgreSQL.
"""

from __future__ import annotations

from datetime import date, datetime

from sqlalchemy import (
    JSON,
    CheckConstraint,
    Date,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class ChannelSummary:
    """Summary of a run's channels as typed columns, so SQL views can use them on any database.

    Measured (bench_runs) and predicted (predictions) runs are summarised alike; rack
    force as a magnitude, since its sign only says which way the drive pushed.
    """

    yoke_pp_um: Mapped[float | None] = mapped_column(Float)
    roll_pp_deg: Mapped[float | None] = mapped_column(Float)
    rack_force_min_N: Mapped[float | None] = mapped_column(Float)
    rack_force_max_N: Mapped[float | None] = mapped_column(Float)
    pinion_torque_min_Nm: Mapped[float | None] = mapped_column(Float)
    pinion_torque_max_Nm: Mapped[float | None] = mapped_column(Float)


class IngestLog(Base):
    """One row per file the inbox ever delivered, whatever became of it."""

    __tablename__ = "ingest_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    file_name: Mapped[str] = mapped_column(String(512))
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    size_bytes: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str | None] = mapped_column(String(32))          # dfq, calypso, bench_csv, bench_tdms, product
    status: Mapped[str] = mapped_column(String(16), index=True)   # ingested | quarantined
    error: Mapped[str | None] = mapped_column(Text)
    stored_as: Mapped[str | None] = mapped_column(String(1024))   # archive or quarantine path
    warnings: Mapped[str | None] = mapped_column(Text)            # one line each: doubted, not refused
    started_at: Mapped[datetime]
    finished_at: Mapped[datetime]


class Product(Base):
    __tablename__ = "products"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    design: Mapped[dict] = mapped_column(JSON)                    # the validated TOML, as a dict
    ingest_id: Mapped[int] = mapped_column(ForeignKey("ingest_log.id"))
    revision: Mapped[int] = mapped_column(Integer, server_default="1")   # its newest ProductRevision


class ProductRevision(Base):
    """Every design a product had: a file with a known id and another design is a new revision."""

    __tablename__ = "product_revisions"
    __table_args__ = (UniqueConstraint("product_id", "revision"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    product_id: Mapped[str] = mapped_column(String(64))
    revision: Mapped[int] = mapped_column(Integer)
    design: Mapped[dict] = mapped_column(JSON)
    ingest_id: Mapped[int] = mapped_column(ForeignKey("ingest_log.id"))


class Rack(Base):
    __tablename__ = "racks"

    serial: Mapped[str] = mapped_column(String(64), primary_key=True)
    product_id: Mapped[str] = mapped_column(String(64), index=True)   # no FK: the product file may come later


class CmmReport(Base):
    """One CMM measurement of one rack (a rack may be re-measured: every one is kept)."""

    __tablename__ = "cmm_reports"
    __table_args__ = (UniqueConstraint("rack_serial", "measured_at", "ingest_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    rack_serial: Mapped[str] = mapped_column(ForeignKey("racks.serial"), index=True)
    product_id: Mapped[str] = mapped_column(String(64))
    measured_at: Mapped[datetime] = mapped_column(index=True)
    batch: Mapped[str | None] = mapped_column(String(64))
    operator: Mapped[str | None] = mapped_column(String(64))
    machine: Mapped[str | None] = mapped_column(String(64))
    source_file: Mapped[str] = mapped_column(String(512))
    ingest_id: Mapped[int] = mapped_column(ForeignKey("ingest_log.id"), index=True)

    # The values belong to the report: deleting it deletes them (the database cascades, see
    # CmmValue.report_id), instead of the ORM nulling their non-null report_id.
    values: Mapped[list["CmmValue"]] = relationship(
        back_populates="report", cascade="all, delete-orphan", passive_deletes=True
    )


class CmmValue(Base):
    """One characteristic of one tooth space in one report, in canonical units."""

    __tablename__ = "cmm_values"
    __table_args__ = (UniqueConstraint("report_id", "key"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    report_id: Mapped[int] = mapped_column(ForeignKey("cmm_reports.id", ondelete="CASCADE"), index=True)
    key: Mapped[str] = mapped_column(String(32))
    kind: Mapped[str] = mapped_column(String(16), index=True)
    space: Mapped[int] = mapped_column(Integer)
    value: Mapped[float | None] = mapped_column(Float)
    nominal: Mapped[float | None] = mapped_column(Float)
    lower_limit: Mapped[float | None] = mapped_column(Float)
    upper_limit: Mapped[float | None] = mapped_column(Float)
    unit: Mapped[str] = mapped_column(String(8))
    attribute: Mapped[int] = mapped_column(Integer, default=0)
    source_line: Mapped[int | None] = mapped_column(Integer)

    report: Mapped[CmmReport] = relationship(back_populates="values")


class GearSet(Base):
    """An assembled steering gear: which rack and pinion went into it."""

    __tablename__ = "gear_sets"

    serial: Mapped[str] = mapped_column(String(64), primary_key=True)
    rack_serial: Mapped[str] = mapped_column(String(64), unique=True)
    pinion_serial: Mapped[str] = mapped_column(String(64), unique=True)
    product_id: Mapped[str] = mapped_column(String(64), index=True)
    # The pinion's lot, from the first bench file that names one (migration 0006); NULL: none did.
    pinion_lot: Mapped[str | None] = mapped_column(String(64))


class BenchRun(ChannelSummary, Base):
    """One end-of-line bench test of a gear set; its samples live in Parquet at ``series_path``."""

    __tablename__ = "bench_runs"
    __table_args__ = (Index("ix_bench_runs_gear_set_test", "gear_set_serial", "test"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    gear_set_serial: Mapped[str] = mapped_column(ForeignKey("gear_sets.serial"))
    test: Mapped[str] = mapped_column(String(16))
    station: Mapped[str] = mapped_column(String(64), index=True)
    operator: Mapped[str] = mapped_column(String(64))
    started_at: Mapped[datetime] = mapped_column(index=True)
    sample_rate_hz: Mapped[float | None] = mapped_column(Float)
    n_samples: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Float)
    stats: Mapped[dict] = mapped_column(JSON)                 # per channel and stroke: min, max, mean, pp
    series_path: Mapped[str] = mapped_column(String(1024))    # relative to the Parquet root
    source_file: Mapped[str] = mapped_column(String(512))
    ingest_id: Mapped[int] = mapped_column(ForeignKey("ingest_log.id"), index=True)


class ModelVersion(Base):
    """One configuration of a model: every prediction names the version that made it.

    A baseline is the model alone (``effects`` empty, ``params_source`` "none"); a
    version with effects says how their parameters were obtained, so two fits of the
    same effects are two versions and their predictions never mix.
    """

    __tablename__ = "model_versions"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(128), unique=True)   # "analytical", "analytical+pinion_runout"
    model: Mapped[str] = mapped_column(String(32))                # registry key: analytical | multibody
    effects: Mapped[list] = mapped_column(JSON)                   # effect names, in the order they apply
    params_source: Mapped[str] = mapped_column(Text)
    code_version: Mapped[str] = mapped_column(String(128))        # rackqc version (+ git describe) that created it
    created_at: Mapped[datetime]


class Prediction(ChannelSummary, Base):
    """One model version's prediction of one bench run; its samples live in Parquet at ``series_path``."""

    __tablename__ = "predictions"
    __table_args__ = (UniqueConstraint("model_version_id", "bench_run_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    model_version_id: Mapped[int] = mapped_column(ForeignKey("model_versions.id"))
    bench_run_id: Mapped[int] = mapped_column(ForeignKey("bench_runs.id"), index=True)
    gear_set_serial: Mapped[str] = mapped_column(ForeignKey("gear_sets.serial"), index=True)
    cmm_report_id: Mapped[int | None] = mapped_column(ForeignKey("cmm_reports.id"), index=True)
    status: Mapped[str] = mapped_column(String(8), index=True)    # ok | error
    error: Mapped[str | None] = mapped_column(Text)
    # sha256 of everything the prediction depends on: unchanged hash, nothing to recompute.
    input_hash: Mapped[str] = mapped_column(String(64))
    series_path: Mapped[str | None] = mapped_column(String(1024))  # relative to the Parquet root; None on error
    # Model error: rms of measured - predicted after one constant offset per run and channel.
    yoke_rms_um: Mapped[float | None] = mapped_column(Float)
    roll_rms_deg: Mapped[float | None] = mapped_column(Float)
    force_rms_N: Mapped[float | None] = mapped_column(Float)
    torque_rms_Nm: Mapped[float | None] = mapped_column(Float)
    computed_at: Mapped[datetime]


# --- quality (rackqc.pipeline.quality.run; docs/quality.md, "Stored classes and flags") -----------

class RackQuality(Base):
    """ISO 1328-1 deviations and classes of one CMM report's rack.

    Classes 1..11, 12 for worse than class 11, NULL when unknown (a CMM value
    missing); ``overall_class`` is the worst characteristic. ``error`` says why a
    report has no classes at all (no product file, a drawing outside the ISO scope).
    """

    __tablename__ = "rack_quality"

    cmm_report_id: Mapped[int] = mapped_column(ForeignKey("cmm_reports.id", ondelete="CASCADE"), primary_key=True)
    product_id: Mapped[str] = mapped_column(String(64))
    single_pitch_um: Mapped[float | None] = mapped_column(Float)         # fp
    cumulative_pitch_um: Mapped[float | None] = mapped_column(Float)     # Fp
    helix_slope_l_um: Mapped[float | None] = mapped_column(Float)        # fHβ, left flank
    helix_slope_r_um: Mapped[float | None] = mapped_column(Float)
    profile_slope_l_um: Mapped[float | None] = mapped_column(Float)      # fHα, left flank
    profile_slope_r_um: Mapped[float | None] = mapped_column(Float)
    single_pitch_class: Mapped[int | None] = mapped_column(Integer)
    cumulative_pitch_class: Mapped[int | None] = mapped_column(Integer)
    helix_slope_l_class: Mapped[int | None] = mapped_column(Integer)
    helix_slope_r_class: Mapped[int | None] = mapped_column(Integer)
    profile_slope_l_class: Mapped[int | None] = mapped_column(Integer)
    profile_slope_r_class: Mapped[int | None] = mapped_column(Integer)
    overall_class: Mapped[int | None] = mapped_column(Integer, index=True)
    # What the classes were read against: d of the formulas (the mating pinion's unless the
    # product overrides it), L_α of fHα, and per characteristic "iso1328-1:2013" or "product table".
    reference_diameter_mm: Mapped[float | None] = mapped_column(Float)
    profile_evaluation_length_mm: Mapped[float | None] = mapped_column(Float)
    tolerance_source: Mapped[dict] = mapped_column(JSON)
    error: Mapped[str | None] = mapped_column(Text)
    input_hash: Mapped[str] = mapped_column(String(64))


class GearSetQuality(Base):
    """What a gear set's flags were judged from: its rack's report, its latest runs, its bench day.

    One row per rack with a CMM report or a gear set: a rack measured but not yet on the bench
    (no gear set yet, ``gear_set_serial`` NULL) has its predicted flags already.
    """

    __tablename__ = "gear_set_quality"

    rack_serial: Mapped[str] = mapped_column(String(64), primary_key=True)   # no FK: a bench file may come first
    gear_set_serial: Mapped[str | None] = mapped_column(ForeignKey("gear_sets.serial"), unique=True)
    product_id: Mapped[str] = mapped_column(String(64), index=True)
    cmm_report_id: Mapped[int | None] = mapped_column(ForeignKey("cmm_reports.id"), index=True)
    rack_drive_run_id: Mapped[int | None] = mapped_column(ForeignKey("bench_runs.id"))
    pinion_drive_run_id: Mapped[int | None] = mapped_column(ForeignKey("bench_runs.id"))
    station: Mapped[str | None] = mapped_column(String(64), index=True)   # of the rack-drive run, else the other
    # The bench day as a date column, since SQLite and PostgreSQL share no date() of a timestamp.
    tested_on: Mapped[date | None] = mapped_column(Date, index=True)
    input_hash: Mapped[str] = mapped_column(String(64))


class QualityFlag(Base):
    """One functional check of one gear set (or rack to be assembled), measured on the bench or
    predicted from the CMM alone.

    value: a peak-to-peak or the ISO class; value_lo/value_hi: the (min, max) magnitude of a
    band check. All NULL when the status is unknown; ``reason`` says why it is not a pass.
    """

    __tablename__ = "quality_flags"
    __table_args__ = (
        UniqueConstraint("rack_serial", "check_name", "source"),
        CheckConstraint("status IN ('pass', 'fail', 'unknown')", name="status"),
        CheckConstraint("source IN ('measured', 'predicted')", name="source"),
        Index("ix_quality_flags_check_source_status", "check_name", "source", "status"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    rack_serial: Mapped[str] = mapped_column(String(64))
    gear_set_serial: Mapped[str | None] = mapped_column(ForeignKey("gear_sets.serial"), index=True)
    check_name: Mapped[str] = mapped_column(String(32))      # "check" is an SQL keyword
    source: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(8))
    value: Mapped[float | None] = mapped_column(Float)
    value_lo: Mapped[float | None] = mapped_column(Float)
    value_hi: Mapped[float | None] = mapped_column(Float)
    limit_lo: Mapped[float | None] = mapped_column(Float)
    limit_hi: Mapped[float | None] = mapped_column(Float)
    unit: Mapped[str] = mapped_column(String(8))
    model_version_id: Mapped[int | None] = mapped_column(ForeignKey("model_versions.id"))   # predicted only
    bench_run_id: Mapped[int | None] = mapped_column(ForeignKey("bench_runs.id"))           # measured only
    cmm_report_id: Mapped[int | None] = mapped_column(ForeignKey("cmm_reports.id"))
    reason: Mapped[str] = mapped_column(Text)


# --- diagnosis (rackqc.pipeline.diagnose.run; docs/diagnosis.md, "Stored diagnoses") ------------

#: Short channel name -> the (constant gain, its standard error) columns of ``diagnoses``.
DIAGNOSIS_GAIN_COLUMNS = {"yoke": ("yoke_gain", "yoke_gain_stderr"), "roll": ("roll_gain", "roll_gain_stderr")}


class Diagnosis(Base):
    """The diagnosis of a gear set's latest rack-drive run against one stored baseline prediction.

    One row per gear set and baseline model version (``analytical``, ``multibody``), replaced when
    its inputs change (``input_hash``: the prediction's own hash, the diagnosis rules, the effects
    registered). ``report`` is :meth:`rackqc.pipeline.diagnose.Diagnosis.to_dict`, from which the
    read side rebuilds the full diagnosis; the typed columns are what SQL views count.
    Per channel the RMS of measured − baseline after one offset per run (``*_rms_*``) and its
    noise floor (``*_floor_*``), in the channel's unit (µm, deg, N).
    """

    __tablename__ = "diagnoses"
    __table_args__ = (
        UniqueConstraint("gear_set_serial", "model_version_id"),
        CheckConstraint("status IN ('ok', 'error')", name="status"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    gear_set_serial: Mapped[str] = mapped_column(ForeignKey("gear_sets.serial"), index=True)
    bench_run_id: Mapped[int] = mapped_column(ForeignKey("bench_runs.id"), index=True)
    model_version_id: Mapped[int] = mapped_column(ForeignKey("model_versions.id"))
    prediction_id: Mapped[int] = mapped_column(ForeignKey("predictions.id"))
    cmm_report_id: Mapped[int | None] = mapped_column(ForeignKey("cmm_reports.id"))
    # Where and when, for the prevalence views: the run's station and bench day (a date column, as
    # gear_set_quality has it), the report's batch, the pinion lot (the gear set's, as its bench
    # log named it; NULL: none did).
    station: Mapped[str] = mapped_column(String(64), index=True)
    tested_on: Mapped[date] = mapped_column(Date, index=True)
    batch: Mapped[str | None] = mapped_column(String(64))
    pinion_lot: Mapped[str | None] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(8))
    error: Mapped[str | None] = mapped_column(Text)
    yoke_rms_um: Mapped[float | None] = mapped_column(Float)
    yoke_floor_um: Mapped[float | None] = mapped_column(Float)
    roll_rms_deg: Mapped[float | None] = mapped_column(Float)
    roll_floor_deg: Mapped[float | None] = mapped_column(Float)
    force_rms_n: Mapped[float | None] = mapped_column(Float)
    force_floor_n: Mapped[float | None] = mapped_column(Float)
    # The constant gain g the diagnosis fitted per channel (measured ≈ (1 + g) × prediction) and its
    # standard error, concluded or not: the population's gain test reads them (docs/diagnosis.md).
    yoke_gain: Mapped[float | None] = mapped_column(Float)
    yoke_gain_stderr: Mapped[float | None] = mapped_column(Float)
    roll_gain: Mapped[float | None] = mapped_column(Float)
    roll_gain_stderr: Mapped[float | None] = mapped_column(Float)
    n_missing: Mapped[int] = mapped_column(Integer, default=0)          # effects concluded missing
    n_unexplained: Mapped[int] = mapped_column(Integer, default=0)      # structures no candidate explains
    unexplained: Mapped[list] = mapped_column(JSON)       # [{channel, domain, description, fraction_of_residual}]
    report: Mapped[dict | None] = mapped_column(JSON)
    input_hash: Mapped[str] = mapped_column(String(64))
    computed_at: Mapped[datetime]

    effects: Mapped[list["DiagnosisEffect"]] = relationship(
        back_populates="diagnosis", cascade="all, delete-orphan", passive_deletes=True
    )


class DiagnosisEffect(Base):
    """One effect a diagnosis concluded missing, with its fitted parameters (units in ``units``)."""

    __tablename__ = "diagnosis_effects"
    __table_args__ = (UniqueConstraint("diagnosis_id", "effect"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    diagnosis_id: Mapped[int] = mapped_column(ForeignKey("diagnoses.id", ondelete="CASCADE"), index=True)
    effect: Mapped[str] = mapped_column(String(64), index=True)
    channels: Mapped[str] = mapped_column(String(64))                   # "yoke+roll": the short names
    explained_fraction: Mapped[float | None] = mapped_column(Float)
    delta_bic: Mapped[float | None] = mapped_column(Float)
    params: Mapped[dict] = mapped_column(JSON)
    units: Mapped[dict] = mapped_column(JSON)

    diagnosis: Mapped[Diagnosis] = relationship(back_populates="effects")
