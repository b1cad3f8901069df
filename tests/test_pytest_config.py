"""The test suite's own configuration: a hung test fails (pytest-timeout) instead of hanging CI."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_a_per_test_timeout_is_configured(pytestconfig: pytest.Config) -> None:
    """pyproject sets a generous per-test timeout (the slowest test takes about 50 s alone) with
    the thread method, which also stops a test stuck in C code."""
    assert pytestconfig.pluginmanager.hasplugin("timeout")
    assert 300 <= float(pytestconfig.getini("timeout")) <= 1800
    assert pytestconfig.getini("timeout_method") == "thread"


def test_a_hung_test_fails_under_the_projects_configuration(tmp_path: Path) -> None:
    """A test that sleeps past its timeout (lowered to 2 s here) ends the run with a non-zero
    exit and a "Timeout" stack dump, under the project's pytest options (warnings are errors:
    the timeout options raise no unknown-option warning)."""
    (tmp_path / "test_hang.py").write_text(
        "import time\n\ndef test_hangs():\n    time.sleep(60)\n", encoding="utf-8"
    )
    t0 = time.monotonic()
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-c", str(ROOT / "pyproject.toml"), "--rootdir",
         str(tmp_path), "-o", "timeout=2", "-p", "no:cacheprovider", str(tmp_path)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert time.monotonic() - t0 < 50
    assert run.returncode != 0
    assert "Timeout" in run.stdout + run.stderr, run.stdout + run.stderr
    assert "PytestConfigWarning" not in run.stdout + run.stderr
