#!/usr/bin/env bash
# The whole test suite: lint, format check, type check, tests. Creates or reuses .venv.
set -euo pipefail
KINCAL_GROUPS="dev"
source "$(dirname "$0")/_venv.sh"
cd "$root"
ruff check src tests benchmarks examples
ruff format --check src tests benchmarks examples
mypy
pytest "$@"
