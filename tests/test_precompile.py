"""``kincal compile`` (issue 15, cold start): after it, a first calibration compiles nothing.

The kernels are compiled into a fresh ``NUMBA_CACHE_DIR``; new interpreters then run
``kincal calibrate`` on pose and marker CSVs and the library on a caller's own (writeable)
arrays, and numba's own counters (every kincal dispatcher's cache misses and hits) must show
that they only loaded kernels. Speed is measured in ``benchmarks/bench_startup.py``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import random_joints
from kincal.dataset import Dataset, write_csv
from kincal.fixture import aria_table2, write_design_csv
from kincal.io.model_file import save_robot
from kincal.kinematics import _readonly, forward_kinematics
from kincal.model import default_identify_mask
from kincal.robots import aria

ROOT = Path(__file__).resolve().parents[1]

#: a new interpreter: run the kincal commands of argv[1] (a JSON list of argument lists) and a
#: library call on a writeable array, then print numba's counters of every kincal kernel
CHILD = """
import json, sys
import numpy as np
import pytest
from kincal.cli import main
from kincal.precompile import kernel_caches
for argv in json.loads(sys.argv[1]):
    sys.argv = ["kincal", *argv]
    try:
        main()
    except SystemExit as exc:
        assert not exc.code, (argv, exc.code)
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics, link_frames
from kincal.robots import aria
q = np.random.default_rng(1).uniform(-1.0, 1.0, (50, 6))  # writeable, the caller's own
forward_kinematics(aria(), q); forward_kinematics(aria(), q[0])
link_frames(aria(), q); identification_jacobian(aria(), q)
print("COUNTERS " + json.dumps([[r.name, r.compiled, r.loaded] for r in kernel_caches()]))
"""


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    env.pop("KINCAL_THREADS", None)
    return env


#: a new interpreter's ``kincal ARGS`` (the console script's entry point)
KINCAL = "import sys; from kincal.cli import main; sys.argv[0] = 'kincal'; sys.exit(main())"


def _python(code: str, *args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """``python -c code args`` in a new interpreter; asserts that it exited 0."""
    res = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True,
                         text=True, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr
    return res


def _counters(stdout: str) -> list[list[object]]:
    line = next(s for s in stdout.splitlines() if s.startswith("COUNTERS "))
    rows: list[list[object]] = json.loads(line.removeprefix("COUNTERS "))
    return rows


def _data(tmp_path: Path) -> tuple[Path, Path, Path]:
    """A pose CSV of a perturbed ARIA, a marker CSV of it (two markers, 30 rows each) and the
    model file of the marker calibration (the position-only default mask, the tool point)."""
    rng = np.random.default_rng(5)
    robot = aria()
    p = robot.parameters.copy()
    m = robot.identify_mask
    p[m] += rng.uniform(-1, 1, int(m.sum())) * np.where(robot.is_length, 5e-4, 1e-3)[m]
    true = robot.with_parameters(p)
    q = random_joints(robot, rng, 30)
    poses = tmp_path / "poses.csv"
    write_csv(poses, Dataset.simulate(true, q), robot)
    T = forward_kinematics(true, q)
    offsets = np.array([[0.0, 0.0, 0.0], [0.05, 0.02, -0.01]])
    M = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], offsets)
    markers = tmp_path / "markers.csv"
    mask = default_identify_mask(robot.links, robot.joint_types, tool=True, position_only=True,
                                 frames=np.r_[robot.base, robot.tool])  # fmt: skip
    model = tmp_path / "points.yaml"
    save_robot(robot.with_identify(mask), model)
    write_csv(markers, Dataset.from_markers(q, M), robot)
    return poses, markers, model


def test_after_kincal_compile_a_first_calibration_compiles_nothing(tmp_path: Path) -> None:
    """``kincal compile`` into an empty cache compiles every kernel (numba's cache misses, and
    the cache files written); new processes then calibrate pose and marker data (the default
    three methods), evaluate the Table 2 fixture by Monte Carlo and call the library on
    writeable arrays with only cache hits."""
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    poses, markers, model = _data(tmp_path)
    res = _python(KINCAL, "compile", env=_env(cache))
    assert "signature(s) compiled" in res.stdout
    written = {p.name.split("-")[0] for p in cache.rglob("*.nbi")}
    assert {"_kernels.chain_range", "_kernels.fk_pose_kernel"} <= written, written
    assert any(n.startswith("_accumulate.") for n in written), written

    design = tmp_path / "table2.csv"
    write_design_csv(design, aria_table2())
    commands = [
        ["calibrate", str(poses), "--robot", "aria", "--out-dir", str(tmp_path / "c1")],
        ["calibrate", str(markers), "--robot", str(model), "--out-dir", str(tmp_path / "c2")],
        ["design", "evaluate", str(design), "--robot", "aria", "--robots", "3",
         "--out-dir", str(tmp_path / "ev")],
    ]  # fmt: skip
    rows = _counters(_python(CHILD, json.dumps(commands), env=_env(cache)).stdout)
    names = {str(r[0]) for r in rows}
    assert {"_kernels.chain_range", "_kernels.fk_pose_kernel"} <= names, rows
    assert all(r[1] == 0 for r in rows), f"compiled after kincal compile: {rows}"
    assert all(int(str(r[2])) >= 1 for r in rows), rows

    # the control: the same run on an empty cache does compile (the counters can fail)
    empty = tmp_path / "empty-cache"
    empty.mkdir()
    res = _python(CHILD, json.dumps(commands[:1]), env=_env(empty))
    assert any(int(str(r[1])) > 0 for r in _counters(res.stdout))


def test_readonly_views_leave_the_callers_array_alone() -> None:
    """The kernels take joint values read-only (one compiled signature for data sets and a
    caller's own arrays): a writeable ``q`` gets a read-only view, and stays writeable."""
    q = np.zeros((3, 6))
    v = _readonly(q)
    assert not v.flags.writeable and q.flags.writeable
    assert np.shares_memory(v, q)
    q[0, 0] = 1.0
    assert v[0, 0] == 1.0
    frozen = v
    assert _readonly(frozen) is frozen
    robot = aria()
    qq = random_joints(robot, np.random.default_rng(2), 8)
    ro = qq.copy()
    ro.setflags(write=False)
    assert np.array_equal(forward_kinematics(robot, qq), forward_kinematics(robot, ro))
    assert qq.flags.writeable


def test_a_compile_numba_could_not_store_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """``kincal compile`` exits 1, naming the kernel and the folder, when a kernel's cache index
    is not where numba says its cache is (it warns and goes on when it cannot write there):
    exit 0 must mean the next run compiles nothing."""
    from typer.testing import CliRunner

    from kincal import precompile
    from kincal.cli import app

    rows = [
        precompile.KernelCache("_kernels.chain_range", 1, 0, 2.5, "/ro/cache", False),
        precompile.KernelCache("_kernels.fk_pose_kernel", 1, 0, 0.5, "/ro/cache", True),
    ]
    monkeypatch.setattr(precompile, "compile_kernels", lambda progress=None: rows)
    res = CliRunner().invoke(app, ["compile"])
    assert res.exit_code == 1, res.output
    assert "_kernels.chain_range" in res.output and "/ro/cache" in res.output
    assert "_kernels.fk_pose_kernel (in" not in res.output
    monkeypatch.setattr(precompile, "compile_kernels", lambda progress=None: rows[1:])
    assert CliRunner().invoke(app, ["compile"]).exit_code == 0


def test_kernel_caches_name_the_index_numba_writes() -> None:
    """Every kernel this process has used is found stored in its cache folder (the suite's
    kernels are cached: the index name kincal looks for is numba's)."""
    from kincal.precompile import kernel_caches

    forward_kinematics(aria(), np.zeros((10, 6)))
    rows = {r.name: r for r in kernel_caches()}
    assert "_kernels.chain_range" in rows
    assert all(r.stored for r in rows.values()), rows


def test_kincal_compile_with_threads_compiles_the_parallel_kernels(tmp_path: Path) -> None:
    """With ``KINCAL_THREADS=2``, ``kincal compile`` also compiles the parallel twins: a new
    process then runs FK and the Jacobian of a large batch on 2 threads with cache hits only."""
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = dict(_env(cache), KINCAL_THREADS="2", NUMBA_NUM_THREADS="2")
    assert "chain_kernel_parallel" in _python(KINCAL, "compile", env=env).stdout
    child = (
        "import json, numpy as np\n"
        "from kincal.jacobian import identification_jacobian\n"
        "from kincal.kinematics import forward_kinematics\n"
        "from kincal.precompile import kernel_caches\n"
        "from kincal.robots import aria\n"
        "q = np.random.default_rng(3).uniform(-1.0, 1.0, (20000, 6))\n"
        "forward_kinematics(aria(), q); identification_jacobian(aria(), q)\n"
        "print('COUNTERS ' + json.dumps([[r.name, r.compiled, r.loaded] for r in kernel_caches()]))\n"
    )
    rows = {str(r[0]): r for r in _counters(_python(child, env=env).stdout)}
    assert "_kernels.chain_kernel_parallel" in rows, rows
    assert all(r[1] == 0 for r in rows.values()), rows
