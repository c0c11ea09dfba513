#!/usr/bin/env bash
# Every benchmark of docs/performance.md, one after the other, each printing its figure as a
# ratio to the limit it measures in the same run:
#   bash benchmarks/run.sh            # the sizes of docs/performance.md (about 20 min, 2 cores)
#   QUICK=1 bash benchmarks/run.sh    # small sizes, to see that each one runs (a few minutes)
# Run it on an otherwise idle machine: wall times measure whatever else shares the cores.
set -euo pipefail
cd "$(dirname "$0")/.."
# The benchmarks write each inbox a moment before ingesting it: no settle time (rackqc.config, docs/ingest.md).
export RACKQC_SETTLE_S=0
# The first Python that has rackqc's dependencies: $PYTHON, the checkout's .venv, the active venv, python3.
PY="${PYTHON:-}"
for candidate in .venv/bin/python "${VIRTUAL_ENV:-.venv}/bin/python" python3; do
    [[ -n "$PY" ]] && break
    "$candidate" -c "import rackqc.pipeline.stages" 2>/dev/null && PY="$candidate"
done
[[ -n "$PY" ]] || { echo "no Python with rackqc installed: activate its venv or set PYTHON" >&2; exit 1; }

if [[ -n "${QUICK:-}" ]]; then
    sizes=(ingest "--sets 20" analytical "--sets 200" multibody "--repeat 1" multibody_facets "--facets 22,0.5"
           diagnose "--sets 2 --repeat 1"
           quality "--sets 20" dask "--sets 4 --repeat 1" nightly "--sets 20" dashboard "--sets 2000 --repeat 2"
           cli "--sets 2000 --repeat 1" tolerance "--racks 10000")
else
    sizes=(ingest "--sets 1000 --workers 2" analytical "--sets 2000" multibody "--repeat 3" multibody_facets ""
           diagnose ""
           quality "--sets 2000" dask "--sets 12 --repeat 2" nightly "--sets 200,2000" dashboard ""
           cli "" tolerance "")
fi

failed=()
for ((i = 0; i < ${#sizes[@]}; i += 2)); do
    name="${sizes[i]}"
    echo "=== benchmarks/bench_$name.py ${sizes[i + 1]}   (load average $(cut -d' ' -f1 /proc/loadavg))"
    # One that fails does not keep the others from running; the run fails at the end, naming it.
    # shellcheck disable=SC2086
    PYTHONUNBUFFERED=1 "$PY" "benchmarks/bench_$name.py" ${sizes[i + 1]} || failed+=("bench_$name.py")
done
if ((${#failed[@]})); then
    echo "=== failed: ${failed[*]}" >&2
    exit 1
fi
