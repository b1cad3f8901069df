#!/usr/bin/env bash
# The whole test suite: lint, format check, type check, import contracts, tests. Creates or reuses .venv.
set -euo pipefail
KINCAL_GROUPS="dev"
source "$(dirname "$0")/_venv.sh"
cd "$root"
# one BLAS thread: the tests' least-squares problems are small, and threaded BLAS on a 2-core
# machine cost 25 % more here (tests/test_identification.py's efficiency test: 40 s vs 32 s)
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
ruff check src tests benchmarks examples
ruff format --check src tests benchmarks examples
mypy
lint-imports --no-cache              # the layer contracts (.importlinter)
python scripts/module_graph.py --check  # private names, importlib detours, local imports
pytest "$@"
