#!/usr/bin/env bash
# The whole test suite: lint, format check, type check, import contracts, tests. Creates or reuses .venv.
set -euo pipefail
KINCAL_GROUPS="dev"
source "$(dirname "$0")/_venv.sh"
cd "$root"
ruff check src tests benchmarks examples
ruff format --check src tests benchmarks examples
mypy
lint-imports --no-cache              # the layer contracts (.importlinter)
python scripts/module_graph.py --check  # private names, importlib detours, local imports
pytest "$@"
