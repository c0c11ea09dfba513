"""The ``rackqc effects list``, ``rackqc diagnose`` and ``rackqc models`` commands, as functions.

Nothing here computes physics or statistics of its own: a gear set is read
with the dashboard's loader (:func:`rackqc.read.gearset.load_gear_set`, the
compute stage's stored predictions and its choice of CMM report), diagnosed
with :func:`rackqc.pipeline.diagnose.diagnose`, aggregated with
:func:`rackqc.pipeline.diagnose.diagnose_population`; the store is opened read-only.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from datetime import datetime
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np
import pandas as pd
from sqlalchemy import select

from rackqc.config import Settings
from rackqc.db import models as m
from rackqc.domain.channels import CHANNELS, PREDICTED, BenchTest

#: The run diagnosis reads (both strokes, every pinion angle).
TEST = BenchTest.RACK_DRIVE
#: The keys of ``rackqc diagnose --json``, and of each of its entries (docs/diagnosis.md, "Command line").
CHANNEL_KEYS = ("rms_residual", "noise_floor", "unit", "structured")
CANDIDATE_KEYS = ("effect", "channel", "explained_fraction", "criterion", "params", "plausible")
UNEXPLAINED_KEYS = ("channel", "description", "fraction_of_residual")
#: Gear sets from which ``diagnose_all`` starts a process pool by default: each worker's start
#: and imports (~2 s) against ~0.2 s of diagnosis a gear set.
POOL_FROM = 40
#: Per-run model error columns of ``predictions``: short channel name -> column.
RMS_COLUMNS = {CHANNELS[name].short: CHANNELS[name].rms_column for name in PREDICTED}


def open_read_only(data: Path | None, db: str | None):
    """The dashboard's read-only store on the configured data folder and database."""
    from rackqc.read.database import Store

    return Store(Settings.load(data_dir=data, db=db))


def plugin_list(plugins: Sequence[str | os.PathLike] | None) -> list[str] | None:
    return [str(p) for p in plugins] if plugins else None


# --- effects list -------------------------------------------------------------------------

def effect_rows(plugins: Sequence[str | os.PathLike] | None = None) -> list[dict]:
    """:func:`~rackqc.effects.registry.describe_effects` with the parameters as one text per effect."""
    from rackqc.effects.registry import describe_effects

    rows = []
    for e in describe_effects(plugin_list(plugins)):
        params = [f"{p['name']} [{p['unit']}] {_bound(p['lower'])}..{_bound(p['upper'])}" for p in e["parameters"]]
        rows.append({**e, "parameters_text": "\n".join(params)})
    return rows


def _bound(value) -> str:
    return "∞" if value is None or (isinstance(value, float) and math.isinf(value) and value > 0) else \
        "-∞" if isinstance(value, float) and math.isinf(value) else f"{value:g}"


# --- diagnose -----------------------------------------------------------------------------

@dataclass(frozen=True)
class GearSetDiagnosis:
    """One gear set's diagnosis and where its baseline came from (``stored`` or ``computed``);
    ``stored_at``: when the nightly diagnosis stage stored it, None if it was computed now."""

    report: dict
    baseline_source: str
    stored_at: datetime | None = None


def contract(report: dict) -> dict:
    """The ``--json`` contract: exactly these keys of :meth:`Diagnosis.to_dict` (docs/diagnosis.md)."""
    return {
        "gear_set": report["gear_set"], "model": report["model"],
        "channels": {name: {k: c[k] for k in CHANNEL_KEYS} for name, c in report["channels"].items()},
        "candidates": [{k: c[k] for k in CANDIDATE_KEYS} for c in report["candidates"]],
        "missing": list(report["missing"]),
        "unexplained": [{k: u[k] for k in UNEXPLAINED_KEYS} for u in report["unexplained"]],
    }


def diagnose_view(view, model: str = "analytical", plugins: Sequence[str | os.PathLike] | None = None,
                  stored_versions: Iterable[str] = (), settings=None, compare: str | None = None) -> GearSetDiagnosis:
    """Diagnose a :class:`~rackqc.read.gearset.GearSetView`'s latest rack-drive run against ``model``.

    The baseline is the compute stage's stored prediction of the version named ``model`` when
    ``stored_versions`` has it; else the model is run here on the same CMM report. ``compare``: another
    model version whose prediction's difference from the baseline competes as a model-form term
    (None: the other baseline's stored prediction of the run when there is one, as the diagnosis
    stage does, :func:`rackqc.read.diagnosis.stored_other`).
    """
    from rackqc.pipeline.diagnose import diagnose
    from rackqc.read.diagnosis import model_baseline, run_data, stored_other

    if TEST not in view.runs:
        raise LookupError(f"Gear set '{view.info['serial']}' has no {TEST} run.")
    run = view.runs[TEST]
    source = "stored" if model in stored_versions and model in run.baselines else "computed"
    # The model's own prediction, not the aligned one the pages plot: offsets are the fit's nuisance.
    baseline = model_baseline(view, model, TEST)
    # The CMM's stated uncertainty (rackqc.toml [cmm_uncertainty], per machine) sets the rack-measurement floor.
    uncertainty = settings.cmm_uncertainty(view.report.get("machine")) if settings is not None else None
    other = (compare, model_baseline(view, compare, TEST)) if compare and compare != model else \
        None if compare else stored_other(view, model, TEST)
    result = diagnose(run_data(view, TEST), view.product, view.rack, baseline, model=model,
                      plugins=plugin_list(plugins), cmm_uncertainty=uncertainty,
                      other_prediction=other[1] if other else None, other_model=other[0] if other else "")
    return GearSetDiagnosis(result.to_dict(), source)


def stored_versions(store, run_id: int) -> set[str]:
    """Model versions with an ok prediction of the bench run."""
    from rackqc.read.gearset import _stored

    with store.connect() as conn:
        stored = _stored(store, conn, [run_id])
    return set() if stored is None else set(stored.loc[stored["status"] == "ok", "version"])


def diagnose_serial(store, serial: str, model: str = "analytical",
                    plugins: Sequence[str | os.PathLike] | None = None, compare: str | None = None,
                    recompute: bool = False) -> GearSetDiagnosis:
    """``rackqc diagnose --serial``; :class:`~rackqc.read.gearset.NotInStore` for an unknown serial.

    The nightly stage's stored diagnosis when it is current (:func:`current_stored_diagnosis`)
    and none of ``plugins``, ``compare`` or ``recompute`` asks for another; else the diagnosis is
    computed."""
    from rackqc.read import queries
    from rackqc.read.gearset import NotInStore, load_gear_set

    with store.connect() as conn:
        known = queries.gear_set(conn, (serial or "").strip()) is not None
        asked_for_more = bool(plugins or compare or recompute)
        stored = None if asked_for_more or not known else current_stored_diagnosis(conn, store.settings,
                                                                                   serial.strip(), model)
    if not known:
        raise NotInStore(f"No gear set '{serial}' in the store ({store.describe()}); check the serial "
                         "(rackqc list names the gear sets).")
    if stored is not None:
        return stored
    view = load_gear_set(store, serial)
    if TEST not in view.runs:
        raise NotInStore(f"Gear set '{serial}' has no {TEST} run to diagnose.")
    return diagnose_view(view, model, plugins, stored_versions(store, view.runs[TEST].run_id), store.settings,
                         compare)


def current_stored_diagnosis(conn, settings, serial: str, model: str) -> GearSetDiagnosis | None:
    """The stored diagnosis of the gear set's latest rack-drive run against the stored baseline
    ``model``, if it is current (:func:`rackqc.pipeline.diagnose.key.why_stale`, the test the
    Diagnose page makes too). None otherwise, or for a store without the diagnosis tables. Reads
    three rows; imports no statistics."""
    from rackqc.pipeline.diagnose.key import why_stale
    from rackqc.read.queries import stored_diagnosis

    row = stored_diagnosis(conn, serial, model)
    if row is None or row["status"] != "ok" or row["report"] is None:
        return None
    br = m.BenchRun
    latest = conn.execute(select(br.id).where(br.gear_set_serial == serial, br.test == TEST.value)
                          .order_by(br.started_at.desc(), br.id.desc()).limit(1)).scalar()
    if why_stale(row, latest, settings.cmm_uncertainty(row["machine"])):
        return None
    return GearSetDiagnosis(row["report"], "stored", row["computed_at"])


def all_serials(store) -> list[str]:
    with store.connect() as conn:
        return list(conn.execute(select(m.GearSet.serial).order_by(m.GearSet.serial)).scalars())


def diagnose_all(store, model: str = "analytical", plugins: Sequence[str | os.PathLike] | None = None,
                 on_total: Callable[[int], None] | None = None, on_gear_set: Callable[[str], None] | None = None,
                 batch: int = 50, workers: int | None = None, dask: str | None = None) -> tuple[list[dict], list[str]]:
    """Every gear set's diagnosis (``to_dict`` data, in serial order), and the serials left out with the reason.

    The baselines are computed on the CMM report the compute stage chose (the loader's rule), not
    read back: for the analytical model that is the stored prediction's value at a fraction of the cost.
    Batches of up to ``batch`` gear sets are loaded and diagnosed together, here (``workers`` 1),
    in ``workers`` processes (None: one per core from :data:`POOL_FROM` gear sets), or on the Dask
    cluster ``dask`` (a LocalCluster of ``workers`` for "local"; :func:`rackqc.pipeline.parallel.executor`).
    """
    from rackqc.pipeline.parallel import executor, worker_count

    serials = all_serials(store)
    if on_total:
        on_total(len(serials))
    plugins = [str(Path(p).absolute()) for p in plugins] if plugins else None   # workers may have another cwd
    workers = worker_count(workers, len(serials), POOL_FROM, dask)
    found: dict[str, tuple[dict | None, str | None]] = {}

    def collect(outcomes: list[tuple[str, dict | None, str | None]]) -> None:
        for serial, report, reason in outcomes:
            found[serial] = (report, reason)
            if on_gear_set:
                on_gear_set(serial)

    if dask is None and (workers <= 1 or len(serials) <= 1):
        for chunk in _chunks(serials, batch):
            collect(diagnose_batch(store, chunk, model, plugins))
    elif serials:
        address = (store.settings.db_url, str(store.settings.data_dir))
        with executor(min(workers, len(serials)), dask, preload=["rackqc.read.explain"]) as pool:
            # Several batches a worker, so one slow batch does not leave the others idle at the end.
            size = max(1, min(batch, math.ceil(len(serials) / (4 * pool.workers))))
            for outcomes in pool.unordered(diagnose_on_worker, _chunks(serials, size), address, model, plugins):
                collect(outcomes)
    reports = [found[s][0] for s in serials if found[s][0] is not None]
    return reports, [f"{s}: {found[s][1]}" for s in serials if found[s][0] is None]


def _chunks(items: list, size: int) -> list[list]:
    return [items[start:start + size] for start in range(0, len(items), size)]


def diagnose_batch(store, serials: list[str], model: str, plugins: list[str] | None
                   ) -> list[tuple[str, dict | None, str | None]]:
    """(serial, diagnosis data, None) or (serial, None, why it was left out) of each of ``serials``."""
    from rackqc.read.gearset import load_many

    views = {v.info["serial"]: v for v in load_many(store, serials)}
    outcomes = []
    for serial in serials:
        try:
            if serial not in views:
                raise LookupError("no CMM report, bench run or product file")
            outcomes.append((serial, diagnose_view(views[serial], model, plugins, settings=store.settings).report, None))
        except (LookupError, ValueError, np.linalg.LinAlgError) as exc:
            outcomes.append((serial, None, str(exc)))
    return outcomes


@lru_cache(maxsize=4)
def _worker_store(db_url: str, data_dir: str):
    """The read-only store of a worker process, opened once (connections never cross processes)."""
    from rackqc.read.database import Store

    return Store(Settings(data_dir=Path(data_dir), db_url=db_url))


def diagnose_on_worker(serials: list[str], address: tuple[str, str], model: str, plugins: list[str] | None
                       ) -> list[tuple[str, dict | None, str | None]]:
    """:func:`diagnose_batch` in a worker process; ``address`` is (database URL, data folder)."""
    return diagnose_batch(_worker_store(*address), serials, model, plugins)


def population_summary(reports: Sequence[dict], by: str | None) -> dict:
    """:func:`~rackqc.pipeline.diagnose.diagnose_population` of the reports, grouped ``by`` (None: one group)."""
    from rackqc.pipeline.diagnose import diagnose_population

    summary = diagnose_population(reports, by=by)
    return {"n_diagnosed": len(reports), "by": by or "all", **summary.to_dict()}


# --- models -------------------------------------------------------------------------------

def model_errors(store) -> pd.DataFrame:
    """Per model version: ok and error rows, and median and mean of each per-run rms column."""
    mv, p = m.ModelVersion, m.Prediction
    cols = [getattr(p, c).label(short) for short, c in RMS_COLUMNS.items()]
    with store.connect() as conn:
        versions = pd.DataFrame(conn.execute(select(mv.id, mv.name, mv.model, mv.effects, mv.params_source)
                                             .order_by(mv.created_at, mv.id)).mappings().all(),
                                columns=["id", "name", "model", "effects", "params_source"])
        rows = pd.DataFrame(conn.execute(select(p.model_version_id, p.status, *cols)).mappings().all(),
                            columns=["model_version_id", "status", *RMS_COLUMNS])
    out = []
    for v in versions.itertuples():
        mine = rows[rows["model_version_id"] == v.id]
        ok = mine[mine["status"] == "ok"]
        row = {"version": v.name, "model": v.model, "effects": ",".join(v.effects or []),
               "params_source": v.params_source, "ok": int(len(ok)), "error": int((mine["status"] != "ok").sum())}
        for short in RMS_COLUMNS:
            values = pd.to_numeric(ok[short], errors="coerce").dropna()
            row[f"{short}_median"] = float(values.median()) if len(values) else math.nan
            row[f"{short}_mean"] = float(values.mean()) if len(values) else math.nan
        out.append(row)
    return pd.DataFrame(out)
