#!/usr/bin/env bash
# The main job: the simulated ARIA calibration study with built-in defaults. Creates or reuses .venv.
set -euo pipefail
KINCAL_GROUPS=""
source "$(dirname "$0")/_venv.sh"
kincal study --out-dir "${KINCAL_OUT:-$root/study-out}" "$@"
