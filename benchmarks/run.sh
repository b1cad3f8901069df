#!/usr/bin/env bash
# Run every benchmarks/bench_*.py, one after another, with the project's interpreter.
# Usage: benchmarks/run.sh [extra args passed to every bench]   (PYTHON=... to override)
# Exit status: non-zero if any benchmark failed (all are still run).
set -u
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
python="${PYTHON:-$here/../.venv/bin/python}"
# single-threaded numbers, whatever the bench sets itself
export NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
status=0
shopt -s nullglob
benches=("$here"/bench_*.py)
if [ ${#benches[@]} -eq 0 ]; then
    echo "no benchmarks/bench_*.py found" >&2
    exit 1
fi
for bench in "${benches[@]}"; do
    echo "=== $(basename "$bench") ==="
    start=$(date +%s)
    if "$python" "$bench" "$@"; then
        echo "=== $(basename "$bench"): ok in $(( $(date +%s) - start )) s ==="
    else
        rc=$?
        echo "=== $(basename "$bench"): FAILED (exit $rc) ===" >&2
        status=1
    fi
    echo
done
exit $status
