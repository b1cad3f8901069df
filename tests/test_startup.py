"""Start-up and per-call cost (issue 15): the settings the ``kincal`` process runs with and the
caches of the one-pose path. Speed itself is measured in ``benchmarks/bench_startup.py``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_console_entry_tunes_and_freezes_the_garbage_collector() -> None:
    """``kincal.cli.main`` (a fresh interpreter) runs the command with the thresholds of
    ``GC_THRESHOLDS`` and freezes the objects at the end, so that the collections at exit skip
    them; ``app`` alone (as the tests call it) leaves the collector as it was."""
    code = (
        "import gc, json, sys\n"
        "from kincal.cli import GC_THRESHOLDS, app, main\n"
        "default = gc.get_threshold()\n"
        "sys.argv = ['kincal', '--version']\n"
        "try:\n    app()\nexcept SystemExit:\n    pass\n"
        "after_app = [gc.get_threshold(), gc.get_freeze_count()]\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "sys.stderr.write(json.dumps([default, after_app, GC_THRESHOLDS, gc.get_threshold(),\n"
        "                             gc.get_freeze_count()]))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin"},
                         check=True)  # fmt: skip
    assert res.stdout.startswith("kincal ")
    default, after_app, wanted, threshold, frozen = json.loads(res.stderr.strip().splitlines()[-1])
    assert after_app == [default, 0]
    assert threshold == wanted != default
    assert frozen > 10_000
