"""Dashboard speed in a real headless Chromium, against the issue's limits.

    python benchmarks/bench_dashboard.py [--sets-per-night 2000] [--nights 365] [--repeat 10]
                                         [--only gear-set|overview|pages|queries] [--sets N]
                                         [--store-cache DIR] [--page overview ...]

The large store (2,000 gear sets a night for 365 nights: 730,000 gear sets, 1.46 million bench
runs and predictions, 730,000 stored diagnoses) is written once into ``--store-cache DIR`` and
reused by later runs of the same size while the code that writes it is unchanged (its name
carries the size, the migration head and a hash of that code); without it, into a temporary
folder removed afterwards. Writing it prints each phase's wall time.

1. Gear-set page: a 12,000-sample rack-drive run (a generated plant's run
   resampled to twice its rate), from navigation start until the measured and
   the analytical traces are drawn; every visit is a new session, so nothing is
   served from the session cache. Limit 1.5 s.
2. Overview over ``--sets`` gear sets written straight into a SQLite store (two
   bench runs, a rack and a CMM report each; the last night's gear sets also get
   CMM values, Parquet series and the quality stage's stored flags, as the night panel reads
   them): from
   navigation start until the trend and the first rows of the gear-set table
   are drawn. Limit 2 s. The night's verdicts come from a callback of their own
   and are timed separately (they are not needed to use the page).
3. Every page over the same store (issue 17: ≤ 1.5 s warm, ≤ 3 s on a fresh session): Overview
   (trend and the first rows, with their stored verdicts), Gear set (badge and traces of one of the
   last night's gear sets, its stored analytical prediction read from Parquet), Diagnose (the page
   and its serial checked; then its stored diagnosis and the night's stored population drawn),
   Models (the error-by-effect chart from the stored versions), Statistics (capability table and
   yield). Fresh: a new Dash session each visit (the session cache cold); warm: the same session again.
   ``--page NAME`` (repeatable) times only the pages whose name starts with NAME (e.g. overview).
   Each visit's CPU time of browser and server is printed beside its wall time.
   The last night's gear sets are ingested-like rows with their series, predicted by the real compute
   stage and judged by the real quality stage; the other nights carry prediction rows without series.
4. The SQL behind every page on its own (``--only queries``), against the warm limit, page by
   page: the Overview's totals, night picker, trend, night's flags and stored diagnoses, grid
   pages (failures first by bucket, a deep page, the search, a sort, their missing effects; and
   the same page sorted by verdict in SQL, which the buckets replace), the gear set as the page
   loads it, the Diagnose page's stored diagnosis and population, the Models page's errors, the
   Statistics page's lists, capability, classes and checks. Several of them are cached per store
   content by the pages (rackqc.dashboard.context.per_store_state): this times their first visit.

Printed as ratios to the limits (< 1 passes): median, 95th percentile and worst visit, with
the machine's load average before and after (browser and server share its cores).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import inspect
import itertools
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import psutil
from sqlalchemy import func, insert, select, update

from rackqc.config import Settings
from rackqc.dashboard import ids
from rackqc.dashboard.app import create_app
from rackqc.db import models as m
from rackqc.db.engine import make_engine, upgrade
from rackqc.db.series import SeriesStore
from rackqc.pipeline.compute import compute, versions_for
from rackqc.pipeline.quality.run import run_quality
from rackqc.pipeline.stages import run_ingest
from rackqc.sample_data.plant import generate_plant

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the browser helpers live with the tests
from headless import chromium, dom_id, serve_in_thread

GEAR_SET_LIMIT_S = 1.5
OVERVIEW_LIMIT_S = 2.0
#: Issue 17: every page warm, and on a fresh session, with 2,000 gear sets a day for a year stored.
WARM_LIMIT_S = 1.5
FRESH_LIMIT_S = 3.0
SAMPLES = 12_000
SETS_PER_NIGHT = 2000
NIGHTS = 365
MIGRATIONS = Path(__file__).resolve().parents[1] / "rackqc" / "db" / "migrations" / "versions"

_DRAWN = """
const h = document.getElementById(arguments[0]);
const p = h && h.querySelector('.js-plotly-plot');
if (!p || !p.data) return null;
const names = p.data.map(t => t.name);
const ok = arguments[1].every(n => names.includes(n)) && p.querySelectorAll('.scatterlayer .trace').length > 0;
return ok ? performance.now() : null;
"""


def wait_ms(driver, script: str, *args, timeout_s: float = 60.0) -> float:
    """performance.now() (ms since navigation start) when ``script`` first returns a value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = driver.execute_script(script, *args)
        if value is not None:
            return float(value)
        time.sleep(0.01)
    raise TimeoutError(f"page did not finish within {timeout_s} s")


def cpu_seconds(driver) -> float:
    """CPU time so far of the browser's processes and of this one (the server's threads).

    Beside the wall time: what a visit costs, whatever else the machine runs meanwhile.
    """
    procs = [psutil.Process(), *psutil.Process(driver.service.process.pid).children(recursive=True)]
    total = 0.0
    for proc in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            times = proc.cpu_times()
            total += times.user + times.system
    return total


def fresh_visit(driver, url: str) -> None:
    """Open ``url`` as a new Dash session (its id lives in sessionStorage), assets still cached."""
    if driver.current_url.startswith("http"):
        driver.execute_script("window.sessionStorage.clear();")
    driver.get("about:blank")
    driver.get(url)


# --- 1. gear-set page -------------------------------------------------------------------------

def store_with_long_run(work: Path) -> tuple[Path, str]:
    """A small plant whose first rack-drive run is resampled to SAMPLES samples."""
    generate_plant(work / "plant", n_sets=2, seed=11, hidden=("pinion_runout",))
    data = work / "store"
    run_ingest(work / "plant" / "inbox", data, None, settle_s=0)
    settings = Settings.load(data_dir=data)
    engine = make_engine(settings.db_url)
    series = SeriesStore(settings.series_root)
    with engine.begin() as conn:
        run = conn.execute(select(m.BenchRun).where(m.BenchRun.test == "rack_drive")
                           .order_by(m.BenchRun.id)).mappings().first()
        frame = series.read_run(run["series_path"])
        t = np.linspace(frame["time"].iloc[0], frame["time"].iloc[-1], SAMPLES)
        long = {c: np.interp(t, frame["time"], frame[c]) for c in frame.columns if c not in ("stroke", "direction")}
        nearest = np.searchsorted(frame["time"].to_numpy(), t).clip(0, len(frame) - 1)
        long.update(stroke=frame["stroke"].to_numpy()[nearest], direction=frame["direction"].to_numpy()[nearest])
        series.write_run(run["gear_set_serial"], Path(run["series_path"]).stem, pd.DataFrame(long))
        conn.execute(update(m.BenchRun).where(m.BenchRun.id == run["id"]).values(n_samples=SAMPLES))
    engine.dispose()
    return data, run["gear_set_serial"]


def bench_gear_set(driver, work: Path, repeat: int) -> tuple[list[float], list[float]]:
    data, serial = store_with_long_run(work)
    app = create_app(Settings.load(data_dir=data), cache_dir=work / "cache-gs")
    names = ["measured, stroke +y", "measured, stroke −y", "analytical, stroke +y", "analytical, stroke −y"]
    with serve_in_thread(app) as url:
        fresh_visit(driver, f"{url}/gear-set?serial={serial}")       # warm-up: assets into the browser cache
        wait_ms(driver, _DRAWN, dom_id(ids.graph(ids.GS_TRACES)), names)
        times, cpus = [], []
        for _ in range(repeat):
            cpu = cpu_seconds(driver)
            fresh_visit(driver, f"{url}/gear-set?serial={serial}")
            times.append(wait_ms(driver, _DRAWN, dom_id(ids.graph(ids.GS_TRACES)), names) / 1000)
            cpus.append(cpu_seconds(driver) - cpu)
    return times, cpus


# --- 2. overview over a large store -------------------------------------------------------------

#: Gear sets written per executemany batch: a year's rows never sit in memory at once.
CHUNK_SETS = 50_000
#: Gear sets of the last night diagnosed by the real diagnosis stage; the others' diagnoses copy theirs.
DIAGNOSED = 12
_SQLITE_DATETIME = "%Y-%m-%d %H:%M:%S.%f"   # SQLAlchemy's DateTime text on SQLite


def _bulk(conn, model, rows) -> int:
    """``rows`` (dicts with the same keys) into ``model``'s table through the driver's executemany, in
    this connection's transaction: SQLAlchemy's per-row parameter processing was most of the time of
    writing a year (5 million rows). Values are converted as SQLAlchemy stores them on SQLite."""
    rows = iter(rows)
    first = next(rows, None)
    if first is None:
        return 0
    table = model.__table__
    columns = list(first)
    convert = []
    for name in columns:
        kind = type(table.c[name].type).__name__
        convert.append((lambda v: None if v is None else v.strftime(_SQLITE_DATETIME)) if kind == "DateTime" else
                       (lambda v: None if v is None else v.isoformat()) if kind == "Date" else
                       (lambda v: None if v is None else json.dumps(v)) if kind == "JSON" else None)
    sql = f"INSERT INTO {table.name} ({', '.join(columns)}) VALUES ({', '.join('?' * len(columns))})"

    def tuples():
        for row in itertools.chain([first], rows):
            yield tuple(row[c] if f is None else f(row[c]) for c, f in zip(columns, convert))

    cursor = conn.connection.driver_connection.cursor()
    cursor.executemany(sql, tuples())
    return cursor.rowcount


def store_key(n_sets: int, per_night: int) -> str:
    """The cached store's name: its size, the migration head and the code that writes it (a change
    of how the store is written builds it again; a change of how it is timed does not)."""
    head = max(f.name.split("_")[0] for f in MIGRATIONS.glob("0*.py"))
    code = "".join(inspect.getsource(f) for f in (_bulk, large_store, copy_diagnoses))
    digest = hashlib.sha256(code.encode()).hexdigest()[:12]
    return f"year-{n_sets}-{per_night}-{head}-{digest}"


def cached_store(cache: Path | None, work: Path, n_sets: int, per_night: int) -> tuple[Path, float, bool]:
    """(data folder, seconds to build it, whether it was reused): built once into ``cache`` (a folder
    kept between runs; None: a temporary one under ``work``), reused while its key matches."""
    target = (cache / store_key(n_sets, per_night)) if cache else work / "year"
    if (target / "complete").exists():
        return target, 0.0, True
    shutil.rmtree(target, ignore_errors=True)
    target.parent.mkdir(parents=True, exist_ok=True)
    demo = work / "demo"
    generate_plant(work / "demo-plant", n_sets=2, seed=5, hidden=("pinion_runout",))
    run_ingest(work / "demo-plant" / "inbox", demo, None, settle_s=0)
    t0 = time.perf_counter()
    large_store(target, n_sets, demo, per_night)
    built = time.perf_counter() - t0
    (target / "complete").write_text(f"{n_sets} gear sets, {per_night} a night, written in {built:.0f} s\n")
    return target, built, False


def large_store(data: Path, n_sets: int, demo: Path, per_night: int = SETS_PER_NIGHT) -> Path:
    """``n_sets`` gear sets in SQLite at ``data``, ``per_night`` a night. The last night's have the CMM
    values and series of a real plant, are predicted, judged and (:data:`DIAGNOSED` of them) diagnosed
    by the real stages; every other run has a stored prediction row and every other gear set a stored
    diagnosis copied from those (as a nightly run of both would leave the tables' sizes)."""
    settings = Settings.load(data_dir=data)
    engine = make_engine(settings.db_url)
    upgrade(engine)
    source = make_engine(Settings.load(data_dir=demo).db_url)
    with source.connect() as conn:
        product = conn.execute(select(m.Product)).mappings().first()
        template_values = pd.DataFrame(conn.execute(select(m.CmmValue).where(
            m.CmmValue.report_id == conn.execute(select(m.CmmReport.id)).scalar())).mappings().all())
        template_runs = {r["test"]: r for r in conn.execute(
            select(m.BenchRun).where(m.BenchRun.gear_set_serial == conn.execute(
                select(m.GearSet.serial)).scalar())).mappings()}
    source.dispose()
    rng = np.random.default_rng(1)
    start = datetime(2024, 1, 1, 6, 0)
    now = datetime.now()
    serials = [f"GS-{i:07d}" for i in range(n_sets)]
    # Counted so that the last night, the one the overview opens on, is a full one; a night's
    # production spread over its 24 hours.
    shift, step_min = -n_sets % per_night, 24 * 60 / per_night
    night = range(n_sets - per_night, n_sets)

    def when(i: int) -> datetime:
        return start + timedelta(days=(i + shift) // per_night, minutes=step_min * ((i + shift) % per_night))

    def run_rows(i: int, yoke: float):
        s, w = serials[i], when(i)
        for k, test in enumerate(("rack_drive", "pinion_drive")):
            t = template_runs[test]
            yield {**{c: t[c] for c in ("sample_rate_hz", "n_samples", "duration_s", "stats", "rack_force_min_N",
                                        "rack_force_max_N", "pinion_torque_min_Nm", "pinion_torque_max_Nm",
                                        "roll_pp_deg")},
                   "id": 2 * i + k + 1, "gear_set_serial": s, "test": test, "station": f"EOL-{1 + i % 4}",
                   "operator": "7", "started_at": w + timedelta(minutes=2 * k),
                   "yoke_pp_um": yoke if test == "rack_drive" else None,
                   "series_path": f"gear_set={s}/{Path(t['series_path']).name}", "source_file": "bench",
                   "ingest_id": 1}

    phase = time.perf_counter()
    with engine.begin() as conn:
        conn.exec_driver_sql("PRAGMA synchronous=OFF")   # a benchmark's store: a crash rebuilds it
        conn.execute(insert(m.IngestLog), [{"id": 1, "file_name": "bench", "sha256": "0" * 64, "size_bytes": 0,
                                            "kind": "bench", "status": "ingested", "started_at": now,
                                            "finished_at": now}])
        conn.execute(insert(m.Product), [{"id": product["id"], "design": product["design"], "ingest_id": 1}])
        for lo in range(0, n_sets, CHUNK_SETS):
            chunk = range(lo, min(lo + CHUNK_SETS, n_sets))
            yoke = rng.normal(35, 8, len(chunk))
            _bulk(conn, m.Rack, ({"serial": f"RK-{i:07d}", "product_id": product["id"]} for i in chunk))
            _bulk(conn, m.GearSet, ({"serial": serials[i], "rack_serial": f"RK-{i:07d}", "pinion_serial": f"PN-{i:07d}",
                                     "product_id": product["id"]} for i in chunk))
            _bulk(conn, m.CmmReport, (
                {"id": i + 1, "rack_serial": f"RK-{i:07d}", "product_id": product["id"],
                 "measured_at": when(i) - timedelta(hours=3), "batch": f"B{i // 100:04d}", "operator": "7",
                 "machine": "CMM1", "source_file": "bench", "ingest_id": 1} for i in chunk))
            _bulk(conn, m.BenchRun, (r for i, y in zip(chunk, yoke) for r in run_rows(i, float(y))))
        values = template_values.drop(columns=["id"]).to_dict("records")
        _bulk(conn, m.CmmValue, (dict(v, report_id=i + 1) for i in night for v in values))
    engine.dispose()
    demo_series = Settings.load(data_dir=demo).series_root
    for i in night:
        folder = settings.series_root / f"gear_set={serials[i]}"
        folder.mkdir(parents=True, exist_ok=True)
        for t in template_runs.values():
            shutil.copy(demo_series / t["series_path"], folder / Path(t["series_path"]).name)
    print(f"  store: {n_sets:,} gear sets' rows written in {time.perf_counter() - phase:.1f} s", file=sys.stderr,
          flush=True)
    phase = time.perf_counter()
    # The night predicted by the compute stage, judged by the quality stage and (the first few)
    # diagnosed by the diagnosis stage, as rackqc nightly would: the pages read what they stored.
    engine = make_engine(settings.db_url)
    series = SeriesStore(settings.series_root)
    compute(engine, series, versions_for("analytical")[0], serials[-per_night:])
    run_quality(engine, series, serials[-per_night:])
    from rackqc.pipeline.diagnose.run import diagnose_stage

    diagnose_stage(engine, series, serials[-per_night:][:DIAGNOSED], workers=1)
    print(f"  store: the night's {per_night:,} gear sets computed, judged ({DIAGNOSED} diagnosed) by the stages "
          f"in {time.perf_counter() - phase:.1f} s", file=sys.stderr, flush=True)
    phase = time.perf_counter()
    with engine.begin() as conn:
        conn.exec_driver_sql("PRAGMA synchronous=OFF")
        version = conn.execute(select(m.ModelVersion.id).where(m.ModelVersion.name == "analytical")).scalar_one()
        first_id = (conn.execute(select(func.max(m.Prediction.id))).scalar() or 0) + 1
        for lo in range(0, n_sets - per_night, CHUNK_SETS):
            chunk = range(lo, min(lo + CHUNK_SETS, n_sets - per_night))
            error = rng.gamma(4.0, 1.5, len(chunk))
            _bulk(conn, m.Prediction, (
                {"id": first_id + 2 * i + k, "model_version_id": version, "bench_run_id": 2 * i + k + 1,
                 "gear_set_serial": serials[i], "cmm_report_id": i + 1, "status": "ok", "error": None,
                 "input_hash": "0" * 64, "series_path": None,
                 "yoke_rms_um": float(e) if k == 0 else None, "roll_rms_deg": 0.002 * float(e) if k == 0 else None,
                 "force_rms_N": float(e) if k == 0 else None, "torque_rms_Nm": 0.005 * float(e) if k == 1 else None,
                 "computed_at": now} for i, e in zip(chunk, error) for k in (0, 1)))
        copy_diagnoses(conn, serials, night, when, first_id)
    print(f"  store: earlier nights' predictions and every diagnosis written in {time.perf_counter() - phase:.1f} s",
          file=sys.stderr, flush=True)
    engine.dispose()
    return data


def copy_diagnoses(conn, serials: list[str], night: range, when, first_prediction_id: int) -> None:
    """Every gear set the diagnosis stage did not diagnose gets one of its real diagnoses, round robin,
    with its own run, prediction, report, station, day and batch (input hash zero: never current)."""
    d, e = m.Diagnosis.__table__, m.DiagnosisEffect.__table__
    templates = [dict(r) for r in conn.execute(select(d)).mappings()]
    effects = {}
    for r in conn.execute(select(e)).mappings():
        effects.setdefault(r["diagnosis_id"], []).append(dict(r))
    done = {t["gear_set_serial"] for t in templates}
    night_predictions = dict(conn.execute(select(m.Prediction.bench_run_id, m.Prediction.id).where(
        m.Prediction.bench_run_id.in_([2 * i + 1 for i in night]))).all())
    next_id = max(t["id"] for t in templates) + 1
    next_effect = (conn.execute(select(func.max(e.c.id))).scalar() or 0) + 1
    todo = [i for i in range(len(serials)) if serials[i] not in done]
    for lo in range(0, len(todo), CHUNK_SETS):
        rows, found = [], []
        for k, i in enumerate(todo[lo:lo + CHUNK_SETS]):
            t = templates[(lo + k) % len(templates)]
            run_id = 2 * i + 1
            rows.append(t | {"id": next_id, "gear_set_serial": serials[i], "bench_run_id": run_id,
                             "prediction_id": night_predictions.get(run_id, first_prediction_id + 2 * i),
                             "cmm_report_id": i + 1, "station": f"EOL-{1 + i % 4}", "tested_on": when(i).date(),
                             "batch": f"B{i // 100:04d}", "input_hash": "0" * 64})
            found += [x | {"id": next_effect + j, "diagnosis_id": next_id} for j, x in enumerate(effects.get(t["id"], []))]
            next_effect += len(effects.get(t["id"], []))
            next_id += 1
        _bulk(conn, m.Diagnosis, rows)
        _bulk(conn, m.DiagnosisEffect, found)


_OVERVIEW_READY = """
const trend = document.getElementById(arguments[0]);
const plot = trend && trend.querySelector('.js-plotly-plot');
const rows = document.querySelectorAll('#' + arguments[1] + ' .ag-row');
return plot && plot.data && plot.data.length && rows.length ? performance.now() : null;
"""
_NIGHT_READY = """
const k = document.getElementById(arguments[0]);
return k && k.innerText.includes('pass') ? performance.now() : null;
"""


def bench_overview(driver, data: Path, work: Path, repeat: int) -> tuple[list[float], list[float], list[float]]:
    app = create_app(Settings.load(data_dir=data), cache_dir=work / "cache-ov")
    ready, night, cpus = [], [], []
    with serve_in_thread(app) as url:
        fresh_visit(driver, url + "/")
        wait_ms(driver, _OVERVIEW_READY, dom_id(ids.graph(ids.OV_TREND)), ids.OV_GRID, timeout_s=120)
        for _ in range(repeat):
            cpu = cpu_seconds(driver)
            fresh_visit(driver, url + "/")
            ready.append(wait_ms(driver, _OVERVIEW_READY, dom_id(ids.graph(ids.OV_TREND)), ids.OV_GRID) / 1000)
            cpus.append(cpu_seconds(driver) - cpu)
            night.append(wait_ms(driver, _NIGHT_READY, ids.OV_KPIS, timeout_s=120) / 1000)
    return ready, night, cpus


# --- 3. every page, fresh and warm ----------------------------------------------------------------

def _text_ready(component_id: str, needle: str) -> str:
    return (f"const e = document.getElementById({component_id!r}); "
            f"return e && e.innerText.includes({needle!r}) ? performance.now() : null;")


_GRAPH_READY = """
const h = document.getElementById(arguments[0]);
const p = h && h.querySelector('.js-plotly-plot');
return p && p.data && p.data.length && p.querySelectorAll('.trace').length ? performance.now() : null;
"""
_GRID_READY = """
const g = document.getElementById(arguments[0]);
return g && Array.from(g.querySelectorAll('.ag-row')).some(r => r.innerText.trim()) ? performance.now() : null;
"""


def page_checks(serial: str) -> dict[str, tuple[str, list]]:
    """Page -> (path, [(what it waits for, script, args)]): the page is ready when all are."""
    return {
        "overview": ("/", [(_GRAPH_READY, [dom_id(ids.graph(ids.OV_TREND))]), (_GRID_READY, [ids.OV_GRID])]),
        "gear set": (f"/gear-set?serial={serial}", [(_text_ready(ids.GS_VERDICT, ""), []),
                                                     (_GRAPH_READY, [dom_id(ids.graph(ids.GS_TRACES))])]),
        "diagnose (page, serial checked)": (f"/diagnose?serial={serial}",
                                            [(_text_ready(ids.DG_LINKS, serial), [])]),
        "diagnose (the stored diagnosis and the night's population)": (
            f"/diagnose?serial={serial}", [(_GRID_READY, [ids.DG_CANDIDATES]),
                                           (_text_ready(ids.DG_POP_STATUS, "stored them"), [])]),
        "models": (f"/models?serial={serial}", [(_GRAPH_READY, [dom_id(ids.graph(ids.MD_VERSIONS + "-ladder"))]),
                                               (_text_ready(ids.MD_SERIAL, serial), [])]),
        "statistics": ("/statistics", [(_GRID_READY, [ids.ST_CAPABILITY_TABLE]),
                                       (_GRAPH_READY, [dom_id(ids.graph(ids.ST_YIELD))])]),
    }


def visit_s(driver, url: str, checks: list, fresh: bool) -> float:
    """Seconds from navigation start until every check holds (fresh: a new Dash session)."""
    if fresh:
        fresh_visit(driver, url)
    else:
        driver.get("about:blank")
        driver.get(url)
    return max(wait_ms(driver, script, *args, timeout_s=120) for script, args in checks) / 1000


def bench_pages(driver, data: Path, work: Path, repeat: int, only: list[str] | None = None
                ) -> dict[str, dict[str, list[float]]]:
    """Per page (those whose name starts with one of ``only``, default all), the fresh-session and
    warm visits and the CPU seconds of each (browser and server), as "fresh", "warm",
    "fresh_cpu", "warm_cpu"."""
    engine = make_engine(Settings.load(data_dir=data).db_url)
    with engine.connect() as conn:
        # One of the last night's gear sets the diagnosis stage diagnosed (its stored report is current).
        serial = conn.execute(select(m.Diagnosis.gear_set_serial).where(m.Diagnosis.input_hash != "0" * 64)
                              .order_by(m.Diagnosis.gear_set_serial.desc())).scalar()
    engine.dispose()
    app = create_app(Settings.load(data_dir=data), cache_dir=work / "cache-pages")
    out: dict[str, dict[str, list[float]]] = {}
    with serve_in_thread(app) as url:
        for name, (path, checks) in page_checks(serial).items():
            if only and not any(name.startswith(o) for o in only):
                continue
            print(f"  timing {name} …", file=sys.stderr, flush=True)
            out[name] = {}
            for kind, fresh in (("fresh", True), ("warm", False)):
                # The first: assets into the browser cache (fresh), this session's caches filled (warm).
                visit_s(driver, url + path, checks, fresh=fresh)
                times, cpus = [], []
                for _ in range(repeat):
                    cpu = cpu_seconds(driver)
                    times.append(visit_s(driver, url + path, checks, fresh=fresh))
                    cpus.append(cpu_seconds(driver) - cpu)
                out[name] |= {kind: times, f"{kind}_cpu": cpus}
    return out


def report(name: str, times: list[float], limit: float, load_before: float, cpus: list[float] = ()) -> None:
    """Median, 95th percentile (nearest rank) and worst, each as a ratio to ``limit``; every visit;
    the median CPU time a visit took of browser and server."""
    ordered = sorted(times)
    median, worst = statistics.median(ordered), ordered[-1]
    p95 = ordered[max(0, -(-95 * len(ordered) // 100) - 1)]
    # Browser and server share this machine's cores: the load says what else wanted them.
    print(f"{name}: median {median:.2f} s, p95 {p95:.2f} s, worst {worst:.2f} s of {len(times)}; ratio to the "
          f"{limit:g} s limit {median / limit:.2f} (p95 {p95 / limit:.2f}, worst {worst / limit:.2f}); "
          f"load average {load_before:.1f} before, {os.getloadavg()[0]:.1f} after")
    print("  visits (s): " + " ".join(f"{t:.2f}" for t in times))
    if cpus:
        print(f"  CPU per visit, browser + server: median {statistics.median(cpus):.2f} s, worst {max(cpus):.2f} s")


def bench_queries(data: Path, repeat: int) -> dict[str, list[float]]:
    """The SQL behind every page without a browser, page by page: seconds per call (the first call
    included), on the last night (the one the pages open on) and one of its gear sets."""
    from rackqc.read import diagnosis, gearset, queries
    from rackqc.read.database import Store

    store = Store(Settings.load(data_dir=data))
    with store.connect() as conn:
        day = queries.test_days(conn, 1)[0]
        serial = conn.execute(select(m.Diagnosis.gear_set_serial).where(m.Diagnosis.input_hash != "0" * 64)
                              .order_by(m.Diagnosis.gear_set_serial)).scalar()
        page = queries.verdict_page(conn, queries.Filters(), 0, 100)[0]["serial"].tolist()
    night = queries.Filters(day_from=day, day_to=day)
    with store.connect() as conn:
        days = queries.test_days(conn)
    ranged = queries.Filters(day_from=days[-1], day_to=days[0])   # the Statistics page's default range
    limits = {pid: (p.limits.yoke_clearance_max_um, p.limits.roll_pp_max_deg) for pid, p in store.products().items()}
    calls = {
        # Overview
        "overview: totals (gear sets, runs, racks)": queries.counts,
        "overview: test days (night picker)": queries.test_days,
        "overview: trend by day": lambda c: queries.trend(c, "day", limits),
        "overview: the night's stored flags": lambda c: queries.quality_summary(c, night),
        "overview: the night's stored diagnoses (prevalence)": lambda c: diagnosis.stored_population(c, night, None),
        "overview: grid, failures first, rows 0-100": lambda c: queries.verdict_page(c, queries.Filters(), 0, 100),
        "overview: grid, failures first, rows 5,000-5,100": lambda c: queries.verdict_page(c, queries.Filters(),
                                                                                           5000, 5100),
        "overview: grid, the page's missing effects": lambda c: queries.missing_effects(c, page),
        "overview: grid, search 'GS-00012'": lambda c: queries.verdict_page(
            c, queries.Filters(serial_contains="GS-00012"), 0, 100),
        "overview: grid, sorted by yoke travel pp": lambda c: queries.verdict_page(c, queries.Filters(), 0, 100,
                                                                                   [("yoke_pp_um", "desc")]),
        "(the grid sorted by verdict in SQL, what the buckets replace)": lambda c: queries.gear_set_page(
            c, queries.Filters(), 0, 100, extra=queries.verdict_columns(),
            default_order=(queries.verdict_columns()["verdict_rank"].asc(),)),
        # Gear set (SQL and its Parquet files)
        "gear set: the gear set, runs, report, predictions, flags": lambda c: gearset.load_gear_set(store, serial),
        # Diagnose
        "diagnose: the gear set's stored diagnosis": lambda c: queries.stored_diagnosis(c, serial),
        "diagnose: the night's population by station": lambda c: diagnosis.stored_population(c, night, "station"),
        # Models
        "models: error per stored version (whole store)": queries.model_version_errors,
        "models: the night's errors per version": lambda c: queries.version_run_errors(c, filters=night),
        "models: the gear set's errors per version": lambda c: queries.version_run_errors(c, serials=[serial]),
        # Statistics (its default range: the test days its picker lists, up to 120)
        "statistics: batches and stations": lambda c: (queries.distinct_values(c, "batch"),
                                                       queries.distinct_values(c, "station")),
        "statistics: capability of the default range": lambda c: queries.capability(c, ranged),
        "statistics: classes and checks of the default range": lambda c: (queries.stored_classes(c, ranged),
                                                              queries.stored_flag_counts(c, ranged)),
    }
    out = {}
    for name, call in calls.items():
        times = []
        for _ in range(repeat):
            with store.connect() as conn:
                t0 = time.perf_counter()
                call(conn)
                times.append(time.perf_counter() - t0)
        out[name] = times
    store.engine.dispose()
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets-per-night", type=int, default=SETS_PER_NIGHT)
    parser.add_argument("--nights", type=int, default=NIGHTS)
    parser.add_argument("--sets", type=int, default=None,
                        help="gear sets in all (benchmarks/run.sh's QUICK size), instead of a night's times nights")
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--only", choices=["gear-set", "overview", "pages", "queries"], default=None)
    parser.add_argument("--page", action="append", default=None,
                        help="with --only pages: time only the pages whose name starts with this (repeatable), "
                             "e.g. overview")
    parser.add_argument("--store-cache", type=Path, default=None,
                        help="folder to build the large store in once and reuse on later runs of the same size "
                             "(e.g. ~/.cache/rackqc-bench); default: a temporary one, removed afterwards")
    args = parser.parse_args()
    if args.sets is not None:
        args.sets_per_night = min(args.sets_per_night, args.sets)
        args.nights = max(1, args.sets // args.sets_per_night)
    n_sets = args.sets_per_night * args.nights
    work = Path(tempfile.mkdtemp(prefix="rackqc-bench-dashboard-"))
    try:
        # A laptop screen's window: what is drawn beyond it costs software rasterising here, not a user.
        with chromium(height=900) as driver:
            if args.only in (None, "gear-set"):
                load = os.getloadavg()[0]
                times, cpus = bench_gear_set(driver, work, args.repeat)
                report(f"gear-set page, {SAMPLES:,}-sample run", times, GEAR_SET_LIMIT_S, load, cpus)
            if args.only == "gear-set":
                return
            cpu0, load = time.process_time(), os.getloadavg()[0]
            data, built, reused = cached_store(args.store_cache, work, n_sets, args.sets_per_night)
            print(f"(store of {n_sets:,} gear sets, {args.sets_per_night:,} a night for {args.nights} nights: "
                  + (f"reused from {data}" if reused else
                     f"written in {built:.1f} s wall, {time.process_time() - cpu0:.1f} s CPU of this process, "
                     f"load average {load:.1f} before, {os.getloadavg()[0]:.1f} after"
                     + (f"; kept in {data} for the next run" if args.store_cache else "")) + ")", flush=True)
            if args.only in (None, "queries"):
                load = os.getloadavg()[0]
                for name, times in bench_queries(data, args.repeat).items():
                    report(f"{name} over {n_sets:,} gear sets", times, WARM_LIMIT_S, load)
            if args.only in (None, "overview"):
                load = os.getloadavg()[0]
                ready, night, cpus = bench_overview(driver, data, work, args.repeat)
                report(f"overview over {n_sets:,} gear sets (trend + first table rows)", ready, OVERVIEW_LIMIT_S,
                       load, cpus)
                report(f"overview: the night's {args.sets_per_night} verdicts (a callback of their own, after the "
                       "trend)", night, OVERVIEW_LIMIT_S, load)
            if args.only in (None, "pages"):
                load = os.getloadavg()[0]
                for name, visits in bench_pages(driver, data, work, args.repeat, args.page).items():
                    report(f"{name}, fresh session", visits["fresh"], FRESH_LIMIT_S, load, visits["fresh_cpu"])
                    report(f"{name}, warm", visits["warm"], WARM_LIMIT_S, load, visits["warm_cpu"])
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
