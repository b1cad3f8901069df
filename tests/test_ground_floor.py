"""The ground floor: the atomic writer, argument checks, the parallel map, units, public API."""

from __future__ import annotations

import math
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kincal
from kincal import _checks, _files, _parallel, units
from kincal.errors import InputError


# -- _files ----------------------------------------------------------------------------------
def test_write_text_is_exact_and_honours_the_umask(tmp_path: Path) -> None:
    """Text is written byte for byte (CRLF kept) with the mode open() would give (umask)."""
    old = os.umask(0o027)
    try:
        p = tmp_path / "a.txt"
        _files.write_text(p, "x\r\ny\n")
        assert p.read_bytes() == b"x\r\ny\n"
        assert stat.S_IMODE(p.stat().st_mode) == 0o640
    finally:
        os.umask(old)
    assert not [q for q in tmp_path.iterdir() if q.name.startswith(".")]


def test_write_files_rolls_back_the_set(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """When the second move fails, the first file is restored: the set is all old or all new."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.write_text("old a")
    b.write_text("old b")
    real = os.replace
    calls: list[str] = []

    def failing(src: str, dst: str | os.PathLike[str]) -> None:
        calls.append(str(dst))
        if Path(dst) == b and src.endswith(".tmp"):
            raise OSError("disk full")
        real(src, dst)

    monkeypatch.setattr(_files.os, "replace", failing)
    with pytest.raises(OSError, match="disk full"):
        _files.write_files([(a, "new a"), (b, b"new b")])
    assert a.read_text() == "old a" and b.read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]


def test_write_via_renders_to_a_temporary_file(tmp_path: Path) -> None:
    """``write_via`` moves what the renderer wrote into place; a failing renderer leaves none."""
    p = tmp_path / "f.bin"
    _files.write_via(p, lambda tmp: Path(tmp).write_bytes(b"\x00\x01"))
    assert p.read_bytes() == b"\x00\x01"

    def boom(tmp: str) -> None:
        raise RuntimeError("render failed")

    with pytest.raises(RuntimeError):
        _files.write_via(tmp_path / "g.bin", boom)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["f.bin"]


def test_result_folder_honours_the_umask_and_carries_the_marker(tmp_path: Path) -> None:
    """``write_folder`` makes the folder with the mode mkdir would give it (umask), its files
    as ``open()`` would, and the completion marker naming the command."""
    old = os.umask(0o027)
    try:
        out = tmp_path / "res"
        _files.write_folder(out, [("a.txt", "a"), ("sub/b.bin", b"\x00")], "calibrate")
        assert stat.S_IMODE(out.stat().st_mode) == 0o750
        assert stat.S_IMODE((out / "a.txt").stat().st_mode) == 0o640
    finally:
        os.umask(old)
    assert (out / "sub/b.bin").read_bytes() == b"\x00"
    assert (out / _files.MARKER).read_text().splitlines()[0] == "command: calibrate"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


# -- _checks ---------------------------------------------------------------------------------
def test_float_array_shapes_and_messages() -> None:
    """Shapes with free sizes and leading batch dimensions; errors name the argument."""
    assert _checks.float_array([[1, 2, 3]], "p", (None, 3)).dtype == np.float64
    assert _checks.float_array(np.zeros((2, 5, 4, 4)), "T", (..., 4, 4)).shape == (2, 5, 4, 4)
    with pytest.raises(InputError, match=r"^p: expected shape \(N, 3\), received \(3,\)$"):
        _checks.float_array([1, 2, 3], "p", (None, 3))
    with pytest.raises(InputError, match=r"^q: must be numeric"):
        _checks.float_array([["a"]], "q", (None, 1))
    with pytest.raises(InputError, match=r"non-finite values in rows \[1\]"):
        _checks.float_array([[0.0, 0.0], [np.nan, 0.0]], "x", (None, 2))
    assert np.isnan(_checks.float_array([np.nan], "t", (None,), finite="no_inf")[0])
    with pytest.raises(InputError, match="infinite"):
        _checks.float_array([np.inf], "t", (None,), finite="no_inf")
    frozen = _checks.float_array([1.0], "v", (1,), frozen=True)
    assert not frozen.flags.writeable


def test_number_integer_choice() -> None:
    """Scalars are checked for type, finiteness and range; bools are not numbers."""
    assert _checks.number(2, "s", low=0.0, strict=True) == 2.0
    for bad in (0.0, -1.0, math.nan, "1", True, None):
        with pytest.raises(InputError, match=r"^s: expected a finite number > 0 \[m\]"):
            _checks.number(bad, "s", low=0.0, strict=True, unit="m")
    assert _checks.integer(3, "k", low=1) == 3
    for bad_int in (0, 2.5, True):
        with pytest.raises(InputError, match=r"^k: expected a finite integer >= 1"):
            _checks.integer(bad_int, "k", low=1)
    assert _checks.choice("ols", "method", ("ols", "opt1")) == "ols"
    with pytest.raises(InputError, match=r"^method: expected one of ols, opt1, got 'lm'$"):
        _checks.choice("lm", "method", ("ols", "opt1"))


# -- _parallel -------------------------------------------------------------------------------
def _draw(seed: np.random.SeedSequence, k: int) -> tuple[int, float]:
    return k, float(np.random.default_rng(seed).normal())


def test_parallel_map_is_ordered_and_identical_across_workers() -> None:
    """Task order and seeded results do not depend on the number of workers or the chunking."""
    tasks = [(s, k) for k, s in enumerate(np.random.SeedSequence(7).spawn(9))]
    done: list[int] = []
    serial = _parallel.parallel_map(_draw, tasks, on_done=done.append)
    assert done == list(range(1, 10))
    two = _parallel.parallel_map(_draw, tasks, jobs=2, chunk=2)
    assert serial == two and [k for k, _ in serial] == list(range(9))
    assert _parallel.parallel_map(_draw, [], jobs=2) == []


def test_parallel_map_default_chunks_are_small_and_ordered() -> None:
    """Without ``chunk``, 40 tasks on 2 workers go in chunks of
    ``ceil(40 / (2 * CHUNKS_PER_WORKER))`` tasks (one ``on_done`` call per chunk, the last
    with 40), and the results are the serial ones in task order."""
    tasks = [(s, k) for k, s in enumerate(np.random.SeedSequence(8).spawn(40))]
    done: list[int] = []
    two = _parallel.parallel_map(_draw, tasks, jobs=2, on_done=done.append)
    size = math.ceil(40 / (2 * _parallel.CHUNKS_PER_WORKER))
    assert len(done) == math.ceil(40 / size) and done[-1] == 40 and done == sorted(done)
    assert two == _parallel.parallel_map(_draw, tasks)


def _warm() -> None:
    """A worker's first task in the test below."""


def _pid_or_fail(k: int) -> int:
    if k == 5:
        raise ZeroDivisionError(f"task {k}")
    return os.getpid()


def test_parallel_map_shares_the_work_with_this_process_and_raises_a_task_error() -> None:
    """With ``jobs=2`` this process computes the first chunk and more while the worker
    starts; a task's exception reaches the caller (in a worker's chunk or in this process's),
    and the map after it works."""
    _parallel.start_workers(1, _warm)  # nothing to start
    _parallel.start_workers(2, _warm)
    pids = _parallel.parallel_map(_pid_or_fail, [(k,) for k in range(5)], jobs=2, chunk=1)
    assert pids[0] == os.getpid() and len(set(pids)) <= 2
    for chunk in (1, 6):
        with pytest.raises(ZeroDivisionError, match="task 5"):
            _parallel.parallel_map(_pid_or_fail, [(k,) for k in range(8)], jobs=2, chunk=chunk)
    tasks = [(s, k) for k, s in enumerate(np.random.SeedSequence(9).spawn(6))]
    assert _parallel.parallel_map(_draw, tasks, jobs=2, chunk=1) == _parallel.parallel_map(
        _draw, tasks
    )


def test_unreachable_dask_scheduler_is_an_input_error() -> None:
    """A scheduler nobody listens on is an InputError naming the address, not a traceback."""
    pytest.importorskip("distributed")
    with pytest.raises(InputError, match=r"tcp://127\.0\.0\.1:9: cannot reach the Dask scheduler"):
        _parallel.parallel_map(
            _draw, [(np.random.SeedSequence(1), 0)], dask_scheduler="tcp://127.0.0.1:9"
        )


# -- units -----------------------------------------------------------------------------------
def test_units_are_one_unit_in_si() -> None:
    """``x_mm * MM`` is metres and ``deg * DEG`` radians; the paper's magnitudes (sec. 2.4)."""
    assert 410.0 * units.MM == pytest.approx(0.41)
    assert 180.0 * units.DEG == math.pi
    assert units.MANUFACTURING_LENGTH == 5e-3 and units.MANUFACTURING_ANGLE == math.radians(5.0)
    assert units.REQUIREMENT_ORIENTATION == math.radians(0.66)
    x = np.linspace(-3.0, 3.0, 101)
    assert np.array_equal(np.degrees(x), x * (180.0 / math.pi))
    assert np.array_equal(np.radians(x), x * (math.pi / 180.0))


# -- the public API --------------------------------------------------------------------------
def test_public_api_after_import_kincal() -> None:
    """``import kincal`` gives the small public API, each name from its one home."""
    robot = kincal.robots.aria()
    assert isinstance(robot, kincal.Robot)
    q = np.zeros((2, 6))
    T = kincal.forward_kinematics(robot, q)
    J = kincal.identification_jacobian(robot, q)
    assert T.shape == (2, 4, 4) and J.shape == (2, 6, 24)
    data = kincal.Dataset.simulate(robot, np.random.default_rng(0).uniform(-1, 1, (12, 6)))
    result = kincal.identify(robot, data, "ols")
    assert isinstance(result, kincal.CalibrationResult) and result.success
    assert set(kincal.__all__) <= set(dir(kincal))
    for name in kincal.__all__:
        assert getattr(kincal, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        kincal.nope  # noqa: B018


def test_import_kincal_pulls_no_scipy_or_numba() -> None:
    """The public API loads on first use: a bare ``import kincal`` imports neither."""
    code = "import sys, kincal; print('scipy' in sys.modules, 'numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_readme_library_example_runs() -> None:
    """The README's "Library" example runs as printed and recovers the changed parameters."""
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Library", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "README.md", "exec"), {})


def test_environment_names_the_numeric_libraries_in_use() -> None:
    """The study records the versions that can move its digits: those of the running process."""
    import numba
    import numpy
    import scipy

    from kincal._version import environment

    env = environment()
    assert env["numpy"] == numpy.__version__
    assert env["scipy"] == scipy.__version__
    assert env["numba"] == numba.__version__
    assert env["python"].count(".") == 2 and env["machine"]


def test_recent_keeps_the_last_values_by_key() -> None:
    """``kincal._memo.Recent``: found by ``==`` on the key, most recent first, the oldest
    dropped beyond its size, None when not kept."""
    from kincal._memo import Recent

    kept: Recent[bytes, int] = Recent(2)
    assert kept.get(b"a") is None
    kept.put(b"a", 1)
    kept.put(b"b", 2)
    assert kept.get(b"".join([b"a"])) == 1 and kept.get(b"b") == 2  # an equal key
    kept.put(b"c", 3)  # drops the oldest, a
    assert kept.get(b"a") is None and kept.get(b"b") == 2 and kept.get(b"c") == 3
    kept.put(b"b", 4)  # the newest value of a key comes first
    assert kept.get(b"b") == 4
    kept.clear()
    assert kept.get(b"b") is None and kept.get(b"c") is None
