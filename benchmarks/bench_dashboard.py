"""Dashboard speed in a real headless Chromium, against the issue's limits.

    python benchmarks/bench_dashboard.py [--sets-per-night 2000] [--nights 365] [--repeat 10]
                                         [--only gear-set|overview|pages|queries] [--sets N]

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
   and its serial checked; the diagnosis itself is computed, not stored, and timed on its own),
   Models (the error-by-effect chart from the stored versions), Statistics (capability table and
   yield). Fresh: a new Dash session each visit (the session cache cold); warm: the same session again.
   The last night's gear sets are ingested-like rows with their series, predicted by the real compute
   stage and judged by the real quality stage; the other nights carry prediction rows without series.
4. The Overview grid's queries on their own (``--only queries``), against the warm limit: the
   failures-first page by bucket, a deep page, the search, a sort, and the same page sorted by
   verdict in SQL, which the buckets replace.

Printed as ratios to the limits (< 1 passes): median, 95th percentile and worst visit, with
the machine's load average before and after (browser and server share its cores).
"""

from __future__ import annotations

import argparse
import contextlib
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
from sqlalchemy import insert, select, update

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
    run_ingest(work / "plant" / "inbox", data, None)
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

def large_store(work: Path, n_sets: int, demo: Path, per_night: int = SETS_PER_NIGHT) -> Path:
    """``n_sets`` gear sets in SQLite, ``per_night`` a night; the last night's with the CMM values and
    series of a real plant, predicted and judged by the real stages; every run a stored prediction."""
    data = work / "large"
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
    with engine.begin() as conn:
        conn.execute(insert(m.IngestLog), [{"id": 1, "file_name": "bench", "sha256": "0" * 64, "size_bytes": 0,
                                            "kind": "bench", "status": "ingested", "started_at": now,
                                            "finished_at": now}])
        conn.execute(insert(m.Product), [{"id": product["id"], "design": product["design"], "ingest_id": 1}])
        serials = [f"GS-{i:07d}" for i in range(n_sets)]
        racks = [f"RK-{i:07d}" for i in range(n_sets)]
        # Counted so that the last night, the one the overview opens on, is a full one.
        shift = -n_sets % per_night
        # A night's production spread over its 24 hours.
        step_min = 24 * 60 / per_night
        when = [start + timedelta(days=(i + shift) // per_night, minutes=step_min * ((i + shift) % per_night))
                for i in range(n_sets)]
        conn.execute(insert(m.Rack), [{"serial": r, "product_id": product["id"]} for r in racks])
        conn.execute(insert(m.GearSet), [{"serial": s, "rack_serial": r, "pinion_serial": "PN" + s[2:],
                                          "product_id": product["id"]} for s, r in zip(serials, racks)])
        conn.execute(insert(m.CmmReport), [
            {"id": i + 1, "rack_serial": r, "product_id": product["id"], "measured_at": w - timedelta(hours=3),
             "batch": f"B{i // 100:04d}", "operator": "7", "machine": "CMM1", "source_file": "bench",
             "ingest_id": 1} for i, (r, w) in enumerate(zip(racks, when))])
        yoke = rng.normal(35, 8, n_sets)
        rows = []
        for i, (s, w) in enumerate(zip(serials, when)):
            for k, test in enumerate(("rack_drive", "pinion_drive")):
                t = template_runs[test]
                rows.append({**{c: t[c] for c in ("sample_rate_hz", "n_samples", "duration_s", "stats",
                                                  "rack_force_min_N", "rack_force_max_N", "pinion_torque_min_Nm",
                                                  "pinion_torque_max_Nm", "roll_pp_deg")},
                             "id": 2 * i + k + 1, "gear_set_serial": s, "test": test,
                             "station": f"EOL-{1 + i % 4}", "operator": "7", "started_at": w + timedelta(minutes=2 * k),
                             "yoke_pp_um": float(yoke[i]) if test == "rack_drive" else None,
                             "series_path": f"gear_set={s}/{Path(t['series_path']).name}", "source_file": "bench",
                             "ingest_id": 1})
        conn.execute(insert(m.BenchRun), rows)
        night = range(n_sets - per_night, n_sets)
        values = template_values.drop(columns=["id"])
        conn.execute(insert(m.CmmValue), [dict(v, report_id=i + 1) for i in night
                                          for v in values.to_dict("records")])
    engine.dispose()
    demo_series = Settings.load(data_dir=demo).series_root
    for i in range(n_sets - per_night, n_sets):
        folder = settings.series_root / f"gear_set={serials[i]}"
        folder.mkdir(parents=True, exist_ok=True)
        for t in template_runs.values():
            shutil.copy(demo_series / t["series_path"], folder / Path(t["series_path"]).name)
    # The night predicted by the compute stage and judged by the quality stage, as rackqc nightly
    # would: the pages read what they stored. Earlier nights: prediction rows without series.
    engine = make_engine(settings.db_url)
    series = SeriesStore(settings.series_root)
    compute(engine, series, versions_for("analytical")[0], serials[-per_night:])
    run_quality(engine, series, serials[-per_night:])
    with engine.begin() as conn:
        version = conn.execute(select(m.ModelVersion.id).where(m.ModelVersion.name == "analytical")).scalar_one()
        error = rng.gamma(4.0, 1.5, len(rows) - 2 * per_night)
        conn.execute(insert(m.Prediction), [
            {"model_version_id": version, "bench_run_id": r["id"], "gear_set_serial": r["gear_set_serial"],
             "cmm_report_id": None, "status": "ok", "input_hash": "0" * 64, "series_path": None,
             "yoke_rms_um": float(e) if r["test"] == "rack_drive" else None,
             "roll_rms_deg": 0.002 * float(e) if r["test"] == "rack_drive" else None,
             "force_rms_N": float(e) if r["test"] == "rack_drive" else None,
             "torque_rms_Nm": 0.005 * float(e) if r["test"] == "pinion_drive" else None, "computed_at": now}
            for r, e in zip(rows[:len(rows) - 2 * per_night], error)])
    engine.dispose()
    return data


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


def year_store(work: Path, n_sets: int, per_night: int) -> tuple[Path, float]:
    """:func:`large_store` from a freshly generated two-gear-set plant, and the seconds it took."""
    demo = work / "demo"
    generate_plant(work / "demo-plant", n_sets=2, seed=5)
    run_ingest(work / "demo-plant" / "inbox", demo, None)
    t0 = time.perf_counter()
    data = large_store(work, n_sets, demo, per_night)
    return data, time.perf_counter() - t0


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
        "diagnose (the diagnosis, computed)": (f"/diagnose?serial={serial}", [(_GRID_READY, [ids.DG_CANDIDATES])]),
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


def bench_pages(driver, data: Path, work: Path, repeat: int) -> dict[str, dict[str, list[float]]]:
    """Per page, the fresh-session and warm visits (seconds)."""
    engine = make_engine(Settings.load(data_dir=data).db_url)
    with engine.connect() as conn:
        serial = conn.execute(select(m.QualityFlag.gear_set_serial).order_by(m.QualityFlag.id.desc())).scalar()
    engine.dispose()
    app = create_app(Settings.load(data_dir=data), cache_dir=work / "cache-pages")
    out: dict[str, dict[str, list[float]]] = {}
    with serve_in_thread(app) as url:
        for name, (path, checks) in page_checks(serial).items():
            print(f"  timing {name} …", file=sys.stderr, flush=True)
            visit_s(driver, url + path, checks, fresh=True)        # assets into the browser cache
            fresh = [visit_s(driver, url + path, checks, fresh=True) for _ in range(repeat)]
            visit_s(driver, url + path, checks, fresh=False)       # this session's caches filled
            warm = [visit_s(driver, url + path, checks, fresh=False) for _ in range(repeat)]
            out[name] = {"fresh": fresh, "warm": warm}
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
    """The Overview grid's queries without a browser: seconds per call (the first call included)."""
    from rackqc.read import queries
    from rackqc.read.database import Store

    store = Store(Settings.load(data_dir=data))
    calls = {
        "grid, failures first, rows 0-100": lambda c: queries.verdict_page(c, queries.Filters(), 0, 100),
        "grid, failures first, rows 5,000-5,100": lambda c: queries.verdict_page(c, queries.Filters(), 5000, 5100),
        "grid, search 'GS-00012'": lambda c: queries.verdict_page(c, queries.Filters(serial_contains="GS-00012"), 0,
                                                                  100),
        "grid, sorted by yoke travel pp": lambda c: queries.verdict_page(c, queries.Filters(), 0, 100,
                                                                         [("yoke_pp_um", "desc")]),
        "the same page sorted by verdict in SQL (what the buckets replace)": lambda c: queries.gear_set_page(
            c, queries.Filters(), 0, 100, extra=queries.verdict_columns(),
            default_order=(queries.verdict_columns()["verdict_rank"].asc(),)),
        "model error per stored version": queries.model_version_errors,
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
            data, built = year_store(work, n_sets, args.sets_per_night)
            print(f"(store of {n_sets:,} gear sets, {args.sets_per_night:,} a night for {args.nights} nights, "
                  f"written in {built:.1f} s)")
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
                for name, visits in bench_pages(driver, data, work, args.repeat).items():
                    report(f"{name}, fresh session", visits["fresh"], FRESH_LIMIT_S, load)
                    report(f"{name}, warm", visits["warm"], WARM_LIMIT_S, load)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
