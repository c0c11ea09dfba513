"""The compute stage on a Dask cluster: 1 and 2 workers against this process and the local pool.

    python benchmarks/bench_dask.py [--sets 30] [--model multibody] [--repeat 2]

Generates a plant, ingests it, then computes every run with ``--model`` (the
multibody model by default, ~1.2 s CPU a run of 6,000 samples, the stage's expensive model) in
each of these ways, side by side in this run, the predictions deleted before
each: this process alone (the reference), the local process pool of 2, a
LocalCluster of 1 worker and one of 2 (both started beforehand and warmed up on
one gear set, as a standing cluster would be; their start is printed apart).
Prints the best wall time of ``--repeat`` rounds (each round runs every case
once, so a change in the neighbours' load hits every case), the speed-up over this
process and the efficiency (speed-up / workers), the CPU seconds the case used
(this process and the cluster's workers; the pool's processes end with the
batch and are not counted), and the load average before and after, since the
VM's 2 cores are shared with other work: the CPU seconds tell the cost of
distributing the work apart from the cores the neighbours leave free.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

from sqlalchemy import delete

from rackqc.db import models
from rackqc.db.engine import make_engine, session_factory, upgrade
from rackqc.db.series import SeriesStore
from rackqc.pipeline.compute import compute, versions_for
from rackqc.pipeline.parallel import local_cluster
from rackqc.pipeline.stages import run_ingest
from rackqc.sample_data.plant import generate_plant


def forget(engine, series: SeriesStore) -> None:
    with session_factory(engine).begin() as s:
        s.execute(delete(models.Prediction))
    shutil.rmtree(series.root / "predictions", ignore_errors=True)


def timed(engine, series, specs, expected: int, client=None, **where) -> tuple[float, float | None]:
    """Wall seconds, and CPU seconds of this process and the cluster's workers (None for the pool,
    whose processes end with the batch)."""
    forget(engine, series)
    workers_cpu = client.run(time.process_time) if client else {}
    start, cpu = time.perf_counter(), time.process_time()
    summary = compute(engine, series, specs, **where)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    assert summary.errors == [] and sum(summary.computed.values()) == expected, summary
    if client:
        cpu += sum(t - workers_cpu[w] for w, t in client.run(time.process_time).items())
    return seconds, None if where.get("workers", 1) > 1 else cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sets", type=int, default=30)
    parser.add_argument("--model", default="multibody", help="a model of the registry, or all")
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()

    from distributed import Client

    work = Path(tempfile.mkdtemp(prefix="rackqc-bench-dask-"))
    try:
        generate_plant(work / "plant", n_sets=args.sets, seed=7)
        data, db = work / "data", f"sqlite:///{work / 'data' / 'rackqc.sqlite'}"
        assert run_ingest(work / "plant" / "inbox", data, db, settle_s=0).exit_code == 0
        engine = make_engine(db)
        upgrade(engine)
        series = SeriesStore(data / "series")
        specs, _ = versions_for(args.model)
        runs = 2 * args.sets * len(specs)

        clusters, started = {}, {}
        for n in (1, 2):
            start = time.perf_counter()
            cluster = local_cluster(n)          # what --dask local starts
            client = Client(cluster, set_as_default=False)
            started[n] = time.perf_counter() - start
            clusters[n] = (cluster, client, client.scheduler_info()["address"])
            # Workers import the models on their first task: a standing cluster has done so.
            compute(engine, series, specs, serials=[f"GS26-{i:05d}" for i in range(1, n + 1)],
                    dask=clusters[n][2])

        cases = {"this process": {"workers": 1}, "process pool, 2": {"workers": 2},
                 "Dask, 1 worker": {"dask": clusters[1][2], "client": clusters[1][1]},
                 "Dask, 2 workers": {"dask": clusters[2][2], "client": clusters[2][1]}}
        workers = {"this process": 1, "process pool, 2": 2, "Dask, 1 worker": 1, "Dask, 2 workers": 2}
        load_before = os.getloadavg()
        best = dict.fromkeys(cases, (float("inf"), None))
        for _ in range(args.repeat):            # rounds over every case, so a change of load hits all alike
            for name, where in cases.items():
                best[name] = min(best[name], timed(engine, series, specs, runs, **where), key=lambda t: t[0])
        load_after = os.getloadavg()
        for cluster, client, _ in clusters.values():
            client.close()
            cluster.close()
        engine.dispose()
    finally:
        shutil.rmtree(work, ignore_errors=True)

    reference, reference_cpu = best["this process"]
    print(f"{args.sets} gear sets, {runs} runs, model {args.model}, best of {args.repeat}; "
          f"load average {load_before[0]:.1f} before, {load_after[0]:.1f} after (1 min); "
          f"{os.cpu_count()} cores")
    print(f"LocalCluster start: {started[1]:.1f} s (1 worker), {started[2]:.1f} s (2 workers), not in the times")
    print(f"{'case':<18}{'wall s':>8}{'s/run':>8}{'speed-up':>10}{'efficiency':>12}{'CPU s':>8}{'CPU ratio':>11}")
    for name, (seconds, cpu) in best.items():
        speedup = reference / seconds
        used = f"{cpu:>8.1f}{reference_cpu / cpu:>11.2f}" if cpu else f"{'–':>8}{'–':>11}"
        print(f"{name:<18}{seconds:>8.2f}{seconds / runs:>8.3f}{speedup:>10.2f}{speedup / workers[name]:>12.2f}{used}")
    print("CPU s: this process and the cluster's workers; CPU ratio: this process alone's CPU over the case's")
    dask_speedup = best["Dask, 1 worker"][0] / best["Dask, 2 workers"][0]
    print(f"Dask 2 workers against 1: speed-up {dask_speedup:.2f}, efficiency {dask_speedup / 2:.2f}")


if __name__ == "__main__":  # a LocalCluster's worker processes re-import this file
    main()
