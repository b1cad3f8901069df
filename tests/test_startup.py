"""Start-up and per-call cost (issue 15): the settings the ``kincal`` process runs with and the
caches of the one-pose path. Speed itself is measured in ``benchmarks/bench_startup.py``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _child(code: str) -> tuple[subprocess.CompletedProcess[str], Any]:
    """``python -c code`` in a new interpreter with this tree's ``src`` and nothing else of
    this process's environment; the process and the JSON of its last line on stderr."""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin"},
                         check=True)  # fmt: skip
    return res, json.loads(res.stderr.strip().splitlines()[-1])


def test_console_entry_tunes_and_freezes_the_garbage_collector() -> None:
    """``kincal.cli.main`` (a fresh interpreter) runs the command without collections during
    start-up (generation 0 at ``START_UP_THRESHOLD``) and freezes the objects at the end, so
    that the collections at exit skip them; the first collection puts Python's thresholds back
    (a long command collects as usual); ``app`` alone (as the tests call it) leaves the
    collector as it was."""
    code = (
        "import gc, json, sys\n"
        "from kincal.cli import START_UP_THRESHOLD, app, main\n"
        "default = gc.get_threshold()\n"
        "sys.argv = ['kincal', '--version']\n"
        "try:\n    app()\nexcept SystemExit:\n    pass\n"
        "after_app = [gc.get_threshold(), gc.get_freeze_count()]\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "after_main = [gc.get_threshold(), gc.get_freeze_count()]\n"
        "gc.collect()\n"
        "sys.stderr.write(json.dumps([default, after_app, START_UP_THRESHOLD, after_main,\n"
        "                             gc.get_threshold()]))\n"
    )
    res, (default, after_app, start_up, after_main, after_collection) = _child(code)
    assert res.stdout.startswith("kincal ")
    assert after_app == [default, 0]
    assert after_main[0] == [start_up, *default[1:]] != default
    assert after_main[1] > 10_000
    assert after_collection == default


def test_kernel_argument_cache_keeps_no_robot_alive() -> None:
    """The kernel-argument cache (its dictionary and the last-robot shortcut of the one-pose
    path) holds no strong reference: a robot used once is freed when the caller drops it, and a
    new robot (possibly at the same address) gets its own arguments, not the dead one's."""
    import gc
    import weakref

    import numpy as np

    from kincal import kinematics
    from kincal.robots import aria

    robot = aria()
    q = np.zeros(6)
    T = kinematics.forward_kinematics(robot, q)
    assert kinematics.kernel_arguments(robot) is kinematics.kernel_arguments(robot)
    ref = weakref.ref(robot)
    del robot
    gc.collect()
    assert ref() is None
    assert kinematics._LAST[0] is None
    moved = aria().with_parameters(aria().parameters + 1e-3)
    assert not np.array_equal(kinematics.forward_kinematics(moved, q), T)
    np.testing.assert_array_equal(kinematics.forward_kinematics(aria(), q), T)


def test_one_pose_fast_path_keeps_every_check() -> None:
    """The one-pose path (a C-contiguous float64 (n,) or (1, n) array) gives the batch's bits
    and still rejects a wrong shape or a non-finite value with ``check_joints``'s messages;
    other inputs (lists, other dtypes, strided views) give the same poses."""
    import numpy as np
    import pytest

    from kincal.kinematics import forward_kinematics
    from kincal.robots import aria

    robot = aria()
    rng = np.random.default_rng(5)
    q = rng.uniform(-1.0, 1.0, (8, 6))
    T = forward_kinematics(robot, q)
    for k in range(8):
        np.testing.assert_array_equal(forward_kinematics(robot, q[k]), T[k : k + 1])
        np.testing.assert_array_equal(forward_kinematics(robot, q[k : k + 1]), T[k : k + 1])
        np.testing.assert_array_equal(forward_kinematics(robot, list(q[k])), T[k : k + 1])
        np.testing.assert_array_equal(
            forward_kinematics(robot, q[k].astype(np.float32).astype(np.float64)),
            forward_kinematics(robot, q[k].astype(np.float32)),
        )
    strided = np.zeros((8, 12))
    strided[:, ::2] = q
    np.testing.assert_array_equal(forward_kinematics(robot, strided[:, ::2]), T)
    np.testing.assert_array_equal(forward_kinematics(robot, strided[3, ::2]), T[3:4])
    for bad in (np.zeros(5), np.zeros((1, 7)), np.zeros((1, 1, 6))):
        with pytest.raises(ValueError, match=r"q: expected shape \(N, 6\)"):
            forward_kinematics(robot, bad)
    for value in (np.nan, np.inf, -np.inf):
        for shape in ((6,), (1, 6), (3, 6)):
            bad = np.zeros(shape)
            bad.flat[2] = value
            with pytest.raises(ValueError, match="q: every value must be finite"):
                forward_kinematics(robot, bad)


def test_import_kincal_and_help_read_no_package_metadata() -> None:
    """``import kincal`` and ``kincal --help`` (fresh interpreters) do not import
    ``importlib.metadata`` (15 ms): the version is looked up when asked for, and it is still
    the installed one (``kincal.__version__``, ``kincal --version``)."""
    code = (
        "import json, sys\n"
        "import kincal\n"
        "after_import = 'importlib.metadata' in sys.modules\n"
        "from kincal.cli import main\n"
        "sys.argv = ['kincal', '--help']\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "after_help = 'importlib.metadata' in sys.modules\n"
        "import importlib.metadata as md\n"
        "try:\n    installed = md.version('kincal')\n"
        "except md.PackageNotFoundError:\n    installed = '0.0.0+unknown'\n"
        "sys.stderr.write(json.dumps([after_import, after_help, kincal.__version__, installed]))\n"
    )
    res, (after_import, after_help, version, installed) = _child(code)
    assert "Commands:" in res.stdout
    assert (after_import, after_help) == (False, False)
    assert version == installed


def test_forward_kinematics_needs_no_scipy_submodule() -> None:
    """``import kincal.kinematics`` loads no scipy subpackage, and a forward-kinematics call (a
    fresh interpreter) only the ``scipy.linalg`` that numba's own set-up imports to find BLAS
    (``numba.np.arraymath``); not ``scipy.spatial``, which brings ``sparse`` and ``special``
    too: ``kincal.spatial`` imports scipy's ``Rotation`` in the functions that use it, which
    still work."""
    code = (
        "import json, sys\n"
        "import numpy as np\n"
        "from kincal.kinematics import forward_kinematics\n"
        "from kincal.robots import aria\n"
        "scipy_at_import = sorted(m for m in sys.modules if m.startswith('scipy.') and "
        "m.split('.')[1][0] != '_' and m != 'scipy.version')\n"
        "forward_kinematics(aria(), np.zeros(6))\n"
        "subpackages = ('scipy.spatial', 'scipy.sparse', 'scipy.special', 'scipy.optimize', "
        "'scipy.stats')\n"
        "loaded = [scipy_at_import, sorted(m for m in subpackages if m in sys.modules)]\n"
        "from kincal.spatial import exp_so3, matrix_from_quat_wxyz, quat_wxyz_from_matrix\n"
        "R = exp_so3([0.1, -0.2, 0.3])\n"
        "err = float(np.abs(matrix_from_quat_wxyz(quat_wxyz_from_matrix(R)) - R).max())\n"
        "sys.stderr.write(json.dumps([loaded, err]))\n"
    )
    loaded, err = _child(code)[1]
    assert loaded == [[], []]
    assert err < 1e-15
