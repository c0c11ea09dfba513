"""A synthetic steering-gear plant: every file of its inbox, and the truth behind them.

``generate_plant(out_dir, n_sets, seed, hidden=...)`` writes

- ``out_dir/inbox/products/<product>.toml``: the drawing;
- ``out_dir/inbox/cmm/``: CMM reports of every rack, from six CMMs that write
  every variant of the contract (see :mod:`rackqc.sample_data.stations`): DFQ files of
  several racks each, CALYPSO ``_chr.txt`` with or without ``_hdr.txt``;
- ``out_dir/inbox/bench/``: a ``rack_drive`` and a ``pinion_drive`` run of every
  gear set, from four benches (TDMS and CSV, differing units);
- ``out_dir/truth.json`` *beside* the inbox: what really happened.

How the files come about
    Racks are made in heat-treatment batches (:mod:`rackqc.sample_data.racks`); each is
    measured on a CMM a few hours before its gear set is tested. A report is
    the true rack plus CMM scatter. About 3 % of racks are measured twice:
    mostly because the first report carries a gross error (the second, a little
    later, is the one to use), sometimes as an audit after the bench test (the
    first one is the one to use). About 4 % of gear sets repeat one test.
    About 0.5 % of DFQ reports flag one value invalid (attribute 129).
    The bench signals are the analytical model's prediction for the *true*
    rack, plus the hidden effects, per-file offsets and sensor noise
    (:mod:`rackqc.sample_data.bench`); hidden effects are named as in the effect
    registry (:func:`rackqc.effects.registry.available_effects`: the built-ins
    and any plug-in, e.g. from ``$RACKQC_PLUGINS``), computed by their own
    ``contribution()``, with parameters drawn per gear set: the built-ins'
    as :mod:`rackqc.sample_data.hidden` says, a plug-in's by its optional
    ``sample_params(rng, product)`` classmethod, else by :func:`plugin_params`.

Determinism
    Everything is drawn from numpy Generators seeded by ``(seed, stream, gear
    set, ...)``: the same seed gives the same bytes, and the racks, schedule,
    offsets and noise do not depend on ``hidden`` (with and without an effect,
    the files differ by that effect alone).

truth.json
    ``seed``, ``n_sets``, ``hidden``, ``start``, ``sets_per_day``, ``product`` (the
    drawing, as in the TOML), ``conventions`` (units and frames, in words),
    ``cmm_scatter``, ``roll_resolution_deg``, ``cmm_machines`` and
    ``bench_stations`` (how each writes its files, noise σ), ``batches`` (their
    distortion), ``racks`` (per serial: batch, damaged space, the true geometry
    per space, and its ``reports``: file, machine, time, gross error, invalid
    key) and ``gear_sets`` (per serial: rack and pinion serials, ``files`` (all
    its files, relative to the inbox), ``effects`` (true parameters in the
    assembly frame), ``model_errors`` (the bench model's, see ``model_errors=``) and
    ``runs``: file, test, attempt, station, operator,
    start time, the CMM file the model should use, the file's ``offsets``
    (``rack_roll`` deg, ``yoke_position`` µm, ``pinion_angle`` deg), ``noise`` σ,
    ``coloured_noise`` (φ, σ of AR(1) noise per channel) and ``effects``: the true
    parameters in *that file's* pinion-angle frame).
"""

from __future__ import annotations

import json
import shutil
import zlib
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

from rackqc.domain.product import Product
from rackqc.domain.records import BenchMeta
from rackqc.effects.base import Effect
from rackqc.effects.builtin import BUILTIN_EFFECTS, for_product
from rackqc.effects.pinion_locked import PerToothEffect, PinionLockedEffect
from rackqc.effects.registry import available_effects
from rackqc.physics.analytical import predict_population
from rackqc.sample_data.bench import (
    RATE_HZ,
    ROLL_RESOLUTION_DEG,
    bench_channels,
    draw_offsets,
    in_file_frame,
    nominal_kinematics,
)
from rackqc.sample_data.design import DEFAULT_PRODUCT, space_positions_mm
from rackqc.sample_data.hidden import (
    OUTSIDE_EFFECTS,
    PER_RUN,
    draw_model_errors,
    draw_params,
    erroneous_prediction,
    hidden_effects,
    outside_effects,
)
from rackqc.sample_data.racks import CMM_SCATTER, Batch, TrueRack, characteristics, draw_batch, make_rack, measure
from rackqc.sample_data.stations import BENCH_STATIONS, CMM_MACHINES, BenchStation, CmmMachine
from rackqc.sample_data.writers import (
    RackMeasurement,
    write_bench_csv,
    write_bench_tdms,
    write_calypso,
    write_dfq,
    write_product,
)
from rackqc.sample_data.writers._text import set_mtime

TESTS = ("rack_drive", "pinion_drive")
BATCH_SIZE = (60, 160)
#: Pinions per pinion lot, assembled in lot order: a few lots a day at 120 gear sets a day.
PINION_LOT_SIZE = (30, 80)
REMEASURE_SHARE = 0.03
AUDIT_SHARE = 0.3                 # of the re-measurements: after the bench, not because of a bad report
RETEST_SHARE = 0.04
INVALID_SHARE = 0.005
BENCH_DELAY = timedelta(hours=3)  # CMM -> assembly -> end-of-line test
PINION_DRIVE_AFTER = timedelta(minutes=2)
CHUNK_SETS = 64                   # gear sets predicted per population call

# Stream numbers of the seeded Generators (one idea each, so adding one never shifts another).
_BATCHES, _FILES, _RACK, _PLAN, _CMM, _BENCH, _EFFECT, _RUN_EFFECT, _MODEL_ERROR, _COLOURED, _PINION_LOTS = range(11)


@dataclass
class _Report:
    rack: TrueRack
    machine: CmmMachine
    measured_at: datetime
    operator: str
    number: int = 1                 # 1st, 2nd measurement of the rack
    gross_error: bool = False
    invalid: bool = False
    values: list[float] = field(default_factory=list)
    attributes: list[int] | None = None
    gross: dict | None = None
    invalid_key: str | None = None
    file: str = ""


@dataclass
class _Run:
    test: str
    attempt: int
    station: BenchStation
    operator: str
    start_time: datetime
    file: str = ""


@dataclass
class _GearSet:
    index: int
    serial: str
    rack: TrueRack
    pinion_serial: str
    reports: list[_Report]
    runs: list[_Run]
    effects: dict = field(default_factory=dict)     # hidden effects' parameters, assembly frame
    model_errors: dict = field(default_factory=dict)  # the bench model's errors (hidden.MODEL_ERRORS)
    pinion_lot: str | None = None                     # written on each of its bench logs


def generate_plant(out_dir: str | Path, n_sets: int, seed: int, hidden: Sequence[str] = (),
                   start: datetime = datetime(2026, 11, 30, 6, 0), sets_per_day: int = 120,
                   product: Product | None = None, overwrite: bool = False,
                   mesh_phase: float | None = None, model_errors: Sequence[str] = (),
                   coloured_noise: Mapping[str, tuple[float, float]] | None = None,
                   pinion_lot_size: tuple[int, int] = PINION_LOT_SIZE) -> dict:
    """Write a plant's inbox and its truth; return the truth (the content of truth.json).

    Parameters
    ----------
    out_dir : directory to write ``inbox/`` and ``truth.json`` into
    n_sets : number of gear sets (each: one rack, one pinion, its CMM reports and bench runs)
    seed : seed of every random draw
    hidden : names of effects to hide in the bench signals (built-in or plug-in, see the effect registry)
    start : plant-local time of the first CMM measurement
    sets_per_day : gear sets measured and tested per day (CMMs 06:00–20:00, benches 3 h later)
    product : the drawing (default :data:`rackqc.sample_data.design.DEFAULT_PRODUCT`)
    overwrite : replace an existing inbox and truth.json instead of refusing
    mesh_phase : if given, every rack drive's encoder zero is placed so that the file's pinion teeth
        mesh at this phase (rack pitches, 0–0.5, :func:`rackqc.domain.kinematics.mesh_phase`) instead
        of at random: 0 is where a per-tooth pattern is hardest to tell from CMM scatter
        (docs/diagnosis.md); the tooth the file calls tooth 1 stays random
    model_errors : names of :data:`rackqc.sample_data.hidden.MODEL_ERRORS` (``engagement_shape``, ``gain``,
        ``position_shift``): the bench follows a model that differs from the seed's analytical one by
        these, each drawn per gear set (truth: ``gear_sets[].model_errors``); ``hidden`` may also name
        effects no catalogue has (:data:`rackqc.sample_data.hidden.OUTSIDE_EFFECTS`)
    coloured_noise : channel -> (φ, σ): AR(1) sensor noise (σ its standard deviation, channel unit)
        added to every rack drive's white noise (truth: ``runs[].coloured_noise``)
    pinion_lot_size : (fewest, most) pinions per lot, each lot's size drawn uniformly; the gear sets
        take their pinions lot after lot, and every bench log names its pinion's lot (``pinion_lot``)
    """
    product = product or DEFAULT_PRODUCT
    effects = _hidden_effects(hidden, product)
    out, inbox = Path(out_dir), Path(out_dir) / "inbox"
    _prepare(inbox, overwrite)

    batches, batch_of_set = _batches(n_sets, seed)
    sets = [_plan_set(i, seed, product, batches[batch_of_set[i]], start, sets_per_day) for i in range(n_sets)]
    for gs, lot in zip(sets, _pinion_lots(n_sets, seed, pinion_lot_size, start.year % 100)):
        gs.pinion_lot = lot
    _measure(sets, product, seed)
    _write_cmm(sets, product, seed, inbox / "cmm")
    write_product(inbox / "products" / f"{product.id}.toml", product)
    for gs in sets:
        gs.model_errors = draw_model_errors(model_errors, _rng(seed, _MODEL_ERROR, gs.index))
    runs_truth = _write_bench(sets, product, seed, effects, inbox / "bench", mesh_phase, dict(coloured_noise or {}))

    truth = _truth(sets, product, seed, hidden=list(effects), start=start, sets_per_day=sets_per_day,
                   batches=batches, runs_truth=runs_truth)
    (out / "truth.json").write_text(json.dumps(truth, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return truth


def restore_report_times(inbox: Path, truth: dict) -> None:
    """Give the CMM files of a copied plant the times they were written with: the latest
    measurement each holds, from truth.json. A git checkout or a copy stamps them now, and a
    CALYPSO _chr.txt without its _hdr.txt is dated by its mtime (docs/formats.md), which would
    put its rack's report after the rack's bench runs (and those runs pending)."""
    latest: dict[str, datetime] = {}
    for rack in truth["racks"].values():
        for report in rack["reports"]:
            when = datetime.fromisoformat(report["measured_at"])
            latest[report["file"]] = max(when, latest.get(report["file"], when))
    for name, when in latest.items():
        if (inbox / name).exists():
            set_mtime(inbox / name, when)


def _prepare(inbox: Path, overwrite: bool) -> None:
    if inbox.exists() and any(inbox.iterdir()):
        if not overwrite:
            raise FileExistsError(f"{inbox} is not empty (pass overwrite=True to replace it)")
        shutil.rmtree(inbox)
    inbox.mkdir(parents=True, exist_ok=True)


def _rng(seed: int, stream: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng([seed, stream, *keys])


def _code(name: str) -> int:
    """A stable number for a name, to key its random stream."""
    return zlib.crc32(name.encode())


# --- hidden effects -----------------------------------------------------------------------

def _hidden_effects(names: Sequence[str], product: Product) -> dict[str, Effect]:
    """Instances of the named effects: built-ins as :func:`rackqc.sample_data.hidden.hidden_effects`, others
    from the effect registry (plug-ins)."""
    names = list(dict.fromkeys(names))
    outside = outside_effects(names, product)
    plugins = [n for n in names if n not in BUILTIN_EFFECTS and n not in outside]
    registry = available_effects() if plugins else {}
    unknown = [n for n in plugins if n not in registry]
    if unknown:
        raise ValueError(f"unknown hidden effect(s) {unknown}; registered effects are {sorted(available_effects())}")
    builtin = hidden_effects([n for n in names if n in BUILTIN_EFFECTS], product)
    return {n: builtin[n] if n in builtin else outside[n] if n in outside else for_product(registry[n], product)
            for n in names}


def _draw(name: str, effect: Effect, product: Product, rng: np.random.Generator) -> dict[str, float]:
    if name in BUILTIN_EFFECTS or name in OUTSIDE_EFFECTS:
        return draw_params(name, effect, product, rng)
    sample = getattr(effect, "sample_params", None)
    params = sample(rng, product) if sample else plugin_params(effect, rng)
    return {k: float(v) for k, v in params.items()}


def plugin_params(effect: Effect, rng: np.random.Generator) -> dict[str, float]:
    """True parameters of a plug-in effect without ``sample_params``: an amplitude between 40 % and
    80 % of its bound (on a side drawn among those its bounds allow), any other parameter uniform
    within its bounds."""
    out = {}
    for p in effect.parameters:
        if p.amplitude:
            sides = [b for b in (p.lower, p.upper) if b != 0.0]
            bound = sides[int(rng.integers(len(sides)))] if sides else 0.0
            out[p.name] = bound * rng.uniform(0.4, 0.8)
        else:
            out[p.name] = rng.uniform(p.lower, p.upper)
    return out


# --- planning ---------------------------------------------------------------------------

def _batches(n_sets: int, seed: int) -> tuple[list[Batch], list[int]]:
    rng = _rng(seed, _BATCHES)
    batches, of_set = [], []
    while len(of_set) < n_sets:
        number = len(batches)
        size = int(rng.integers(BATCH_SIZE[0], BATCH_SIZE[1] + 1))
        batches.append(draw_batch(f"B{number + 1:02d}", number, _rng(seed, _BATCHES, number)))
        of_set += [number] * size
    return batches, of_set[:n_sets]


def _pinion_lots(n_sets: int, seed: int, size: tuple[int, int], yy: int) -> list[str]:
    """Each gear set's pinion lot (``PL26-001``, ...): lots of a drawn size, taken one after another."""
    rng = _rng(seed, _PINION_LOTS)
    lots: list[str] = []
    while len(lots) < n_sets:
        lots += [f"PL{yy:02d}-{len(set(lots)) + 1:03d}"] * int(rng.integers(size[0], size[1] + 1))
    return lots[:n_sets]


def _choose(rng: np.random.Generator, options: Sequence, shares: Iterable[float]):
    p = np.asarray(list(shares), dtype=float)
    return options[int(rng.choice(len(options), p=p / p.sum()))]


def _plan_set(i: int, seed: int, product: Product, batch: Batch, start: datetime,
              sets_per_day: int) -> _GearSet:
    """Serials, the rack, when and where it is measured and tested."""
    yy, number = start.year % 100, i + 1
    rack = make_rack(product, f"RK{yy:02d}-{number:05d}", batch, _rng(seed, _RACK, i))
    rng = _rng(seed, _PLAN, i)
    day, k = divmod(i, sets_per_day)
    spacing = timedelta(hours=14) / sets_per_day
    measured = start + timedelta(days=day) + k * spacing + timedelta(seconds=int(rng.integers(0, 60)))
    measured = measured.replace(microsecond=0)

    def cmm_report(when: datetime, machine: CmmMachine | None = None, **kw) -> _Report:
        machine = machine or _choose(rng, CMM_MACHINES, (m.share for m in CMM_MACHINES))
        return _Report(rack, machine, when, str(rng.choice(machine.operators)), **kw)

    first = cmm_report(measured)
    bench_start = measured + BENCH_DELAY + timedelta(minutes=int(rng.integers(0, 20)))
    reports = [first]
    if rng.random() < REMEASURE_SHARE:
        if rng.random() < AUDIT_SHARE:
            reports.append(cmm_report(bench_start + timedelta(minutes=int(rng.integers(60, 360)))))
        else:
            first.gross_error = True
            again = first.machine if rng.random() < 0.5 else None
            reports.append(cmm_report(measured + timedelta(minutes=int(rng.integers(20, 90))), again))
    for k_report, report in enumerate(reports, start=1):
        report.number = k_report
    if rng.random() < INVALID_SHARE:
        dfq = [r for r in reports if r.machine.software == "dfq"]
        if dfq:
            dfq[int(rng.integers(len(dfq)))].invalid = True

    station = _choose(rng, BENCH_STATIONS, (s.share for s in BENCH_STATIONS))
    operator = str(rng.choice(station.operators))
    runs = [_Run("rack_drive", 1, station, operator, bench_start),
            _Run("pinion_drive", 1, station, operator, bench_start + PINION_DRIVE_AFTER)]
    if rng.random() < RETEST_SHARE:
        test = "rack_drive" if rng.random() < 0.7 else "pinion_drive"
        again = station if rng.random() < 0.7 else _choose(rng, BENCH_STATIONS, (s.share for s in BENCH_STATIONS))
        when = bench_start + timedelta(minutes=int(rng.integers(5, 40)))
        runs.append(_Run(test, 2, again, str(rng.choice(again.operators)), when))
    return _GearSet(i, f"GS{yy:02d}-{number:05d}", rack, f"PN{yy:02d}-{number:05d}", reports, runs)


def _measure(sets: list[_GearSet], product: Product, seed: int) -> None:
    """The values of every CMM report (true rack + scatter, gross errors, invalid flags)."""
    for gs in sets:
        rng = _rng(seed, _CMM, gs.index)
        for report in gs.reports:
            report.values, report.gross = measure(product, gs.rack, rng, form=report.machine.measures_form,
                                                  outlier=report.gross_error)
            if report.invalid:
                chars = _characteristics(product, report.machine)
                j = int(rng.integers(1, len(chars)))           # any but POS_01
                tol = (chars[j].upper - chars[j].nominal) if chars[j].upper is not None else 1.0
                report.values[j] += 5 * tol                   # what the CMM wrote before flagging it
                report.attributes = [0] * len(chars)
                report.attributes[j] = 129
                report.invalid_key = chars[j].key


def _characteristics(product: Product, machine: CmmMachine):
    return characteristics(product, machine.pitch_unit, machine.angle_unit, machine.measures_form)


# --- CMM files --------------------------------------------------------------------------

def _letters(i: int) -> str:
    """a, b, ..., z, aa, ab, ...: the suffix of a machine's i-th file of a day."""
    text = ""
    i += 1
    while i:
        i, r = divmod(i - 1, 26)
        text = chr(ord("a") + r) + text
    return text


def _write_cmm(sets: list[_GearSet], product: Product, seed: int, folder: Path) -> None:
    rng = _rng(seed, _FILES)
    reports = [r for gs in sets for r in gs.reports]
    for machine in CMM_MACHINES:
        mine = sorted((r for r in reports if r.machine is machine), key=lambda r: (r.measured_at, r.rack.serial))
        if machine.software == "calypso":
            _write_calypso_reports(mine, product, machine, rng, folder)
        else:
            _write_dfq_reports(mine, product, machine, rng, folder)


def _write_dfq_reports(reports: list[_Report], product: Product, machine: CmmMachine,
                       rng: np.random.Generator, folder: Path) -> None:
    chars = _characteristics(product, machine)
    by_day: dict = {}
    for r in reports:
        by_day.setdefault(r.measured_at.date(), []).append(r)
    for day, todays in sorted(by_day.items()):
        lo, hi = machine.racks_per_file
        chunks, at = [], 0
        while at < len(todays):
            size = int(rng.integers(lo, hi + 1))
            chunks.append(todays[at:at + size])
            at += size
        for number, chunk in enumerate(chunks):
            name = f"{machine.name}_{day:%Y%m%d}_{_letters(number)}.dfq"
            forms = ([str(f) for f in rng.choice(["compact", "kfield"], size=len(chunk))]
                     if machine.form == "mixed" else machine.form)
            racks = [RackMeasurement(r.rack.serial, r.measured_at, r.values, r.attributes, batch=r.rack.batch,
                                     operator=r.operator, machine=machine.name, gage=machine.gage) for r in chunk]
            path = write_dfq(folder / name, product.id, f"Steering rack {product.id}", chars, racks, form=forms,
                             encoding=machine.encoding, newline=machine.newline, decimal=machine.decimal,
                             n_fields=machine.n_fields, batch_operator_lines=machine.batch_operator_lines)
            set_mtime(path, chunk[-1].measured_at)
            for r in chunk:
                r.file = f"cmm/{name}"


def _write_calypso_reports(reports: list[_Report], product: Product, machine: CmmMachine,
                           rng: np.random.Generator, folder: Path) -> None:
    chars = _characteristics(product, machine)
    for r in reports:
        stem = f"{product.id}_{r.rack.serial}" + (f"_{r.number}" if r.number > 1 else "")
        rack = RackMeasurement(r.rack.serial, r.measured_at, r.values)
        write_calypso(folder / f"{stem}_chr.txt", product.id, chars, rack, unit_column=machine.unit_column,
                      hdr=bool(rng.random() < machine.hdr_share), operator_id=r.operator,
                      machine_serial=machine.serial)
        r.file = f"cmm/{stem}_chr.txt"


# --- bench files ------------------------------------------------------------------------

def _write_bench(sets: list[_GearSet], product: Product, seed: int, effects: dict,
                 folder: Path, mesh_phase: float | None = None,
                 coloured: dict | None = None) -> dict[str, list[dict]]:
    """Write every run; return per gear set the truth of its runs."""
    kins = nominal_kinematics(product)
    truth: dict[str, list[dict]] = {}
    for at in range(0, len(sets), CHUNK_SETS):
        chunk = sets[at:at + CHUNK_SETS]
        racks = [gs.rack.geometry for gs in chunk]
        predicted = {test: predict_population(product, racks, kins[test]).channels() for test in TESTS}
        for row, gs in enumerate(chunk):
            set_params = {name: _draw(name, e, product, _rng(seed, _EFFECT, gs.index, _code(name)))
                          for name, e in effects.items() if name not in PER_RUN}
            gs.effects = set_params
            truth[gs.serial] = [
                _write_run(gs, run, n, product, kins[run.test],
                           erroneous_prediction(product, gs.rack.geometry, kins[run.test].rack_position_mm,
                                                gs.model_errors, {ch: v[row] for ch, v in predicted[run.test].items()}),
                           effects, set_params, seed, folder, mesh_phase, coloured)
                for n, run in enumerate(gs.runs)]
    return truth


def _write_run(gs: _GearSet, run: _Run, n: int, product: Product, kin, baseline: dict, effects: dict,
               set_params: dict, seed: int, folder: Path, mesh_phase: float | None = None,
               coloured: dict | None = None) -> dict:
    rng = _rng(seed, _BENCH, gs.index, n)
    offsets = draw_offsets(run.test, rng, run.station.pinion_zero_at_start)
    if mesh_phase is not None and run.test == "rack_drive":
        offsets["pinion_angle"] = _zero_for_phase(offsets["pinion_angle"], kin, product, mesh_phase)
    kin_file = in_file_frame(kin, offsets["pinion_angle"])
    file_params = {}
    for name, effect in effects.items():
        params = (_draw(name, effect, product, _rng(seed, _RUN_EFFECT, gs.index, _code(name), n))
                  if name in PER_RUN else set_params[name])
        if isinstance(effect, PinionLockedEffect):
            params = effect.shift_pinion_zero(params, _frame_shift(effect, offsets["pinion_angle"]))
        file_params[name] = params
    coloured = coloured if run.test == "rack_drive" else {}
    data = bench_channels(product, run.test, kin_file, gs.rack.geometry, baseline,
                          [(effects[name], p) for name, p in file_params.items()],
                          offsets, run.station.noise, rng, coloured)

    spec = run.station.file_for(run.test)
    name = f"{gs.serial}_{run.test}" + ("" if run.attempt == 1 else f"_{run.attempt}") + f".{spec.format}"
    meta = BenchMeta(gs.serial, gs.rack.serial, gs.pinion_serial, product.id, run.test, run.station.name,
                     run.operator, run.start_time, pinion_lot=gs.pinion_lot)
    writer = write_bench_tdms if spec.format == "tdms" else write_bench_csv
    path = writer(folder / name, meta, data, RATE_HZ, units=spec.units)
    set_mtime(path, run.start_time + timedelta(seconds=len(kin.time_s) / RATE_HZ))
    run.file = f"bench/{name}"

    used = max((r for r in gs.reports if r.measured_at < run.start_time), key=lambda r: r.measured_at)
    recorded = set(data)
    return {
        "file": run.file, "test": run.test, "attempt": run.attempt, "station": run.station.name,
        "operator": run.operator, "start_time": run.start_time.isoformat(), "cmm_file": used.file,
        "pinion_encoder": "single-turn" if run.test == "rack_drive" else "multi-turn",
        "offsets": dict(offsets),
        "noise": {ch: s for ch, s in run.station.noise.items() if ch in recorded},
        "effects": {name: dict(p) for name, p in file_params.items()},
        "coloured_noise": {ch: {"phi": phi, "sigma": sigma} for ch, (phi, sigma) in (coloured or {}).items()
                           if ch in recorded},
    }


def _zero_for_phase(drawn_deg: float, kin, product: Product, phase: float) -> float:
    """The encoder offset nearest below ``drawn_deg`` (by whole teeth, so which tooth is tooth 1
    stays as drawn) at which the run's teeth mesh at ``phase``."""
    from rackqc.domain.kinematics import mesh_shift

    z = product.pinion.teeth
    pitch = 360.0 / z
    at_zero = mesh_shift(kin.pinion_angle_deg, kin.rack_position_mm, space_positions_mm(product), z)
    return float((pitch * np.floor(drawn_deg / pitch) + (phase - at_zero) * pitch) % 360.0)


def _frame_shift(effect: Effect, offset_deg: float) -> float:
    """The pinion-zero shift to apply to ``effect``'s parameters for a file whose encoder reads
    θ + ``offset_deg``.

    A per-tooth deviation belongs to a tooth, and a file's frame only says which
    tooth it calls tooth 1: the values are relabelled by the whole tooth nearest
    to the offset, never resampled between teeth. A fractional shift would blend
    neighbouring teeth (``shift_tooth_values``) and hide, in the file, a pattern
    up to half as large as the pinion's, differently in every file.
    """
    if isinstance(effect, PerToothEffect):
        pitch = 360.0 / effect.teeth
        return pitch * round(offset_deg / pitch)
    return offset_deg


# --- truth ------------------------------------------------------------------------------

CONVENTIONS = {
    "units": "mm, deg, µm (yoke, pitch, form), N, N·m, s; per-space arrays are spaces 01..N",
    "bench_signal": "file value = analytical prediction for the TRUE rack + hidden effects (file frame) "
                    "+ offsets + Gaussian noise (σ in 'noise'); rack roll then quantised to roll_resolution_deg",
    "pinion_angle": "file angle = assembly-frame angle + offsets.pinion_angle; assembly frame: 0 where the "
                    "rack is at -75 mm, growing 360° per rack travel of one pinion revolution; rack_drive "
                    "files wrap it at 360° (single-turn), pinion_drive files count on (multi-turn)",
    "effects": "runs[].effects: true parameters in that file's pinion-angle frame (what a fit of that file "
               "should find; per-tooth values relabelled by the whole tooth nearest the encoder offset); "
               "gear_sets[].effects: the same in the assembly frame",
    "cmm_report": "report value = true value + Gaussian CMM scatter (σ in cmm_scatter, file units); POS "
                  "reported at nominal; a report with gross_error carries that error on one key",
    "cmm_file": "the report the model should use for a run: the latest measured before the run started",
}


def _truth(sets: list[_GearSet], product: Product, seed: int, hidden: list[str], start: datetime,
           sets_per_day: int, batches: list[Batch], runs_truth: dict) -> dict:
    racks = {}
    gear_sets = {}
    for gs in sets:
        racks[gs.rack.serial] = gs.rack.as_dict() | {"reports": [
            {"file": r.file, "machine": r.machine.name, "operator": r.operator,
             "measured_at": r.measured_at.isoformat(), "gross_error": r.gross, "invalid_key": r.invalid_key}
            for r in gs.reports]}
        runs = runs_truth[gs.serial]
        gear_sets[gs.serial] = {
            "rack_serial": gs.rack.serial, "pinion_serial": gs.pinion_serial, "pinion_lot": gs.pinion_lot,
            "files": sorted({r.file for r in gs.reports} | {run["file"] for run in runs}),
            "effects": {name: dict(p) for name, p in gs.effects.items()},
            "model_errors": dict(gs.model_errors),
            "runs": runs,
        }
    return {
        "seed": seed, "n_sets": len(sets), "hidden": hidden, "start": start.isoformat(),
        "sets_per_day": sets_per_day, "inbox": "inbox", "product": product.model_dump(mode="json"),
        "conventions": CONVENTIONS, "cmm_scatter": CMM_SCATTER, "roll_resolution_deg": ROLL_RESOLUTION_DEG,
        "cmm_machines": {m.name: m.describe() for m in CMM_MACHINES},
        "bench_stations": {s.name: s.describe() for s in BENCH_STATIONS},
        "batches": {b.name: b.as_dict() for b in batches},
        "racks": racks, "gear_sets": gear_sets,
    }
