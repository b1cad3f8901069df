"""Outputs (issue 14): special files are never replaced, every write failure is one error naming
the path with nothing half written, and multi-file results are written as a unit.

Tests run as root here, where ``chmod 0o555`` does not stop a write: read-only folders are
simulated by making the file system calls fail with ``EACCES``/``EROFS`` (and tested for real
when not root). A full disk is ``os.write`` raising ``ENOSPC`` part-way through a file.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from kincal import _files
from kincal.cli import app
from kincal.dataset import Dataset
from kincal.errors import InputError, OutputError
from kincal.io.motive import MotiveRigidBody, MotiveTake, write_motive_csv
from kincal.kinematics import forward_kinematics
from kincal.report import write_report
from kincal.report import writer as report_writer
from kincal.robots import aria
from kincal.study import ExperimentConfig, StudyConfig, StudyResult, run_study

runner = CliRunner()


# -- helpers ---------------------------------------------------------------------------------
def _snapshot(root: Path) -> dict[str, bytes | str]:
    """Every entry under ``root``: file bytes, or the kind of a non-regular entry."""
    out: dict[str, bytes | str] = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        st = os.lstat(p)
        out[rel] = p.read_bytes() if stat.S_ISREG(st.st_mode) else stat.filemode(st.st_mode)[0]
    return out


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _symlink_to_fifo(path: Path) -> Path:
    target = _fifo(path.with_name(path.name + ".target"))
    path.symlink_to(target)
    return path


def _char_device(path: Path) -> Path:
    try:  # the node of /dev/null (1, 3), made inside tmp_path: never the real one
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:
        pytest.skip("making a character device needs root (CAP_MKNOD)")
    return path


def _folder(path: Path) -> Path:
    path.mkdir()
    (path / "keep.txt").write_text("mine")
    return path


def _symlink_to_file(path: Path) -> Path:
    target = path.with_name(path.name + ".target")
    target.write_text("target")
    path.symlink_to(target)
    return path


SPECIAL: dict[str, tuple[Callable[[Path], Path], str]] = {
    "fifo": (_fifo, "FIFO"),
    "symlink to a fifo": (_symlink_to_fifo, "symbolic link"),
    "symlink to a file": (_symlink_to_file, "symbolic link"),
    "character device": (_char_device, "character device"),
    "folder": (_folder, "folder"),
}


@pytest.fixture
def full_disk(monkeypatch: pytest.MonkeyPatch) -> Callable[..., None]:
    """``full_disk(after=k, code=ENOSPC)``: from the (k+1)-th ``os.write`` of the writer on,
    write a few bytes and then raise ``OSError(code)``, as a disk that fills up does."""

    def install(after: int = 0, code: int = errno.ENOSPC) -> None:
        real = os.write
        calls = [0]

        def write(fd: int, data: Any) -> int:
            calls[0] += 1
            if calls[0] <= after:
                return real(fd, data)
            if len(data) > 4 and calls[0] == after + 1:
                return real(fd, bytes(data[:4]))  # a partial write, then the error
            raise OSError(code, os.strerror(code))

        monkeypatch.setattr(_files.os, "write", write)

    return install


def _leftovers(folder: Path) -> list[str]:
    """Hidden temporary files or folders (``.name.*.tmp|.old|.partial``) left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# -- the atomic writer: special files ----------------------------------------------------------
@pytest.mark.parametrize("case", list(SPECIAL))
@pytest.mark.parametrize("how", ["write_text", "write_bytes", "write_via", "write_files"])
def test_special_file_destination_is_refused_and_left_untouched(
    tmp_path: Path, case: str, how: str
) -> None:
    """A FIFO, a symlink (to a FIFO or to a file), a character device (made in tmp_path) and a
    folder are refused before anything is written, with an OutputError (exit 2 class) naming
    the path and what it is; the node is still what it was and no temporary file is left."""
    make, kind = SPECIAL[case]
    dst = make(tmp_path / "out.csv")
    before = _snapshot(tmp_path)
    mode = os.lstat(dst).st_mode
    rendered: list[str] = []
    writers: dict[str, Callable[[], None]] = {
        "write_text": lambda: _files.write_text(dst, "x"),
        "write_bytes": lambda: _files.write_bytes(dst, b"x"),
        "write_via": lambda: _files.write_via(dst, rendered.append),
        "write_files": lambda: _files.write_files([(tmp_path / "other.csv", "y"), (dst, "x")]),
    }
    with pytest.raises(OutputError, match=kind) as info:
        writers[how]()
    assert isinstance(info.value, InputError) and isinstance(info.value, OSError)
    assert info.value.file == str(dst) and str(info.value).startswith(f"{dst}: ")
    assert "not a regular file" in str(info.value)
    assert rendered == []  # refused before rendering anything
    assert os.lstat(dst).st_mode == mode
    assert _snapshot(tmp_path) == before  # nothing written, not even other.csv


def test_proc_self_fd_is_refused() -> None:
    """``/proc/self/fd/1`` (a symbolic link to the terminal or pipe) is refused, not replaced."""
    if not os.path.islink("/proc/self/fd/1"):
        pytest.skip("no /proc/self/fd on this system")
    with pytest.raises(OutputError, match="symbolic link"):
        _files.check_output_file("/proc/self/fd/1")


# -- the atomic writer: missing folder, read-only, permission, full disk ----------------------
def test_missing_folder_is_an_output_error_and_creates_nothing(tmp_path: Path) -> None:
    """A destination in a missing folder: OutputError naming the path and the folder; the
    folder is not created."""
    dst = tmp_path / "nope" / "a.csv"
    with pytest.raises(OutputError, match=r"folder .*nope' does not exist") as info:
        _files.write_text(dst, "x")
    assert str(dst) in str(info.value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("code", "reason"),
    [(errno.EACCES, "permission denied"), (errno.EROFS, "read-only file system")],
)
def test_read_only_folder_is_an_output_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, code: int, reason: str
) -> None:
    """Creating the temporary file fails as in a read-only folder (simulated: tests run as
    root): OutputError naming the destination, its errno kept, the old file unchanged."""
    dst = tmp_path / "a.csv"
    dst.write_text("old")

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(_files.tempfile, "mkstemp", refuse)
    with pytest.raises(OutputError, match=reason) as info:
        _files.write_text(dst, "new")
    assert info.value.errno == code and str(info.value).startswith(f"{dst}: cannot write")
    assert dst.read_text() == "old"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root ignores 0o555")
def test_read_only_folder_for_real(tmp_path: Path) -> None:
    """A real read-only folder (not root): OutputError naming the path, nothing written."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="permission denied"):
            _files.write_text(ro / "a.csv", "x")
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize(
    ("code", "reason"),
    [(errno.ENOSPC, "no space left on device"), (errno.EDQUOT, "disk quota exceeded")],
)
def test_full_disk_leaves_the_old_file_and_no_temporary(
    tmp_path: Path, full_disk: Callable[..., None], code: int, reason: str
) -> None:
    """A disk that fills up part-way through the file (ENOSPC, EDQUOT): OutputError naming the
    path, the previous file byte for byte as it was, no temporary file left."""
    dst = tmp_path / "a.csv"
    dst.write_bytes(b"old content\n")
    full_disk(after=0, code=code)
    with pytest.raises(OutputError, match=reason) as info:
        _files.write_text(dst, "new content " * 1000)
    assert info.value.errno == code and str(dst) in str(info.value)
    assert dst.read_bytes() == b"old content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]


# -- result folders as a unit ------------------------------------------------------------------
def _write_result(tmp: Path, names: dict[str, str]) -> None:
    for rel, text in names.items():
        (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
        _files.write_text(tmp / rel, text)


def test_staged_folder_writes_and_replaces_a_previous_result_whole(tmp_path: Path) -> None:
    """A new result folder (missing parents made) gets its files and the marker naming the
    command; a second run replaces it as a whole (files of the first run not written again
    are gone); no temporary sibling is left."""
    out = tmp_path / "a" / "b" / "res"
    with _files.staged_folder(out, "study") as tmp:
        assert tmp.parent == out.parent and not out.exists()
        _write_result(tmp, {"x.txt": "1", "sub/y.txt": "2"})
    assert (out / _files.MARKER).read_text().splitlines()[0] == "command: study"
    assert (out / "x.txt").read_text() == "1" and (out / "sub/y.txt").read_text() == "2"
    with _files.staged_folder(out, "study") as tmp:
        _write_result(tmp, {"x.txt": "3"})
    assert sorted(p.name for p in out.iterdir()) == [_files.MARKER, "x.txt"]
    assert (out / "x.txt").read_text() == "3"
    assert _leftovers(out.parent) == []


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_interrupted_folder_leaves_the_previous_result_whole(
    tmp_path: Path, exc: BaseException
) -> None:
    """An exception (KeyboardInterrupt included) in the middle of writing: the previous result
    is byte for byte whole, the temporary folder is removed, nothing new looks complete; with
    no previous result, neither the folder nor the parents made for it remain."""
    out = tmp_path / "res"
    _files.write_folder(out, [("x.txt", "old"), ("y.txt", "old y")], "study")
    before = _snapshot(out)
    with pytest.raises(type(exc)):
        with _files.staged_folder(out, "study") as tmp:
            _files.write_text(tmp / "x.txt", "new")
            raise exc
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
    fresh = tmp_path / "p" / "q" / "fresh"
    with pytest.raises(type(exc)):
        with _files.staged_folder(fresh, "study") as tmp:
            _files.write_text(tmp / "x.txt", "new")
            raise exc
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_full_disk_inside_a_result_folder_names_the_folder_and_file(
    tmp_path: Path, full_disk: Callable[..., None]
) -> None:
    """ENOSPC on the second file of a result: OutputError naming the result folder and the
    file, the previous result whole, no temporary sibling."""
    out = tmp_path / "res"
    _files.write_folder(out, [("x.txt", "old")], "design evaluate")
    before = _snapshot(out)
    full_disk(after=1)
    with pytest.raises(OutputError, match=r"cannot write b\.txt: no space left on device") as e:
        _files.write_folder(out, [("a.txt", "new a"), ("b.txt", "new b" * 100)], "design evaluate")
    assert str(e.value).startswith(f"{out}: ") and "previous result" in str(e.value)
    assert e.value.errno == errno.ENOSPC
    assert _snapshot(out) == before and _leftovers(tmp_path) == []


def test_failed_final_rename_restores_the_previous_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """When the rename of the new folder into place fails, the previous result (already moved
    aside) is moved back: the result is whole and nothing is left beside it."""
    out = tmp_path / "res"
    _files.write_folder(out, [("x.txt", "old")], "study")
    before = _snapshot(out)
    real = os.replace

    def replace(src: Any, dst: Any) -> None:
        if str(src).endswith(".partial"):
            raise OSError(errno.EIO, "I/O error")
        real(src, dst)

    monkeypatch.setattr(_files.os, "replace", replace)
    with pytest.raises(OutputError, match="I/O error"):
        _files.write_folder(out, [("x.txt", "new")], "study")
    assert _snapshot(out) == before and _leftovers(tmp_path) == []


def test_unrelated_folders_are_never_replaced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A non-empty folder without the marker (``--out .``, ``--out ~``), the result of another
    command, a regular file, the working folder and its parents, and the root are refused
    before anything is written; an empty folder is used."""
    mine = _folder(tmp_path / "mine")
    other = tmp_path / "other"
    _files.write_folder(other, [("x.txt", "x")], "calibrate")
    afile = tmp_path / "file"
    afile.write_text("f")
    work = tmp_path / "work"
    _files.write_folder(work, [("x.txt", "x")], "study")
    before = _snapshot(tmp_path)
    cases = {
        mine: "not a previous kincal study result",
        other: "holds a kincal calibrate result",
        afile: "not a folder",
        Path("/"): "root folder",
    }
    for path, match in cases.items():
        with pytest.raises(OutputError, match=match):
            _files.write_folder(path, [("x.txt", "new")], "study")
    monkeypatch.chdir(work)
    for path in (Path("."), work, tmp_path):
        with pytest.raises(OutputError, match=r"current working folder|not a previous"):
            _files.write_folder(path, [("x.txt", "new")], "study")
    assert _snapshot(tmp_path) == before
    empty = tmp_path / "empty"
    empty.mkdir()
    _files.write_folder(empty, [("x.txt", "new")], "study")
    assert (empty / "x.txt").read_text() == "new" and (empty / _files.MARKER).is_file()


def test_write_folder_refuses_names_outside_the_folder(tmp_path: Path) -> None:
    """``write_folder`` writes only relative names inside the folder (not the marker)."""
    for rel in ("/etc/x", "../x", _files.MARKER, ""):
        with pytest.raises(ValueError, match="relative file name"):
            _files.write_folder(tmp_path / "r", [(rel, "x")], "study")
    assert list(tmp_path.iterdir()) == []


# -- the study report --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def small_study() -> StudyResult:
    """A small pure-geometric study, no Monte Carlo robots, no experiment, OLS only."""
    cfg = StudyConfig(
        seed=5, robots=0, nongeometric=False, methods=("ols",), n_region=20, n_workspace=20,
        mc_region=10, mc_workspace=10, pose_starts=1, jobs=1,
        experiment=ExperimentConfig(enabled=False),
    )  # fmt: skip
    return run_study(cfg)


def test_interrupted_study_report_leaves_the_previous_report_whole(
    tmp_path: Path, small_study: StudyResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C after the data sets and figures of a new report are written (while the HTML is
    rendered): the previous report folder is byte for byte whole, no new data set sits beside
    it and nothing new looks complete."""
    out = tmp_path / "report"
    write_report(small_study, out, dpi=20)
    assert (out / _files.MARKER).read_text().startswith("command: study\n")
    before = _snapshot(out)

    def interrupted(*args: Any, **kwargs: Any) -> str:
        raise KeyboardInterrupt

    monkeypatch.setattr(report_writer, "render_html", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_report(small_study, out, dpi=21)
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    with pytest.raises(KeyboardInterrupt):
        write_report(small_study, tmp_path / "new", dpi=21)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_study_cli_exit_2_on_a_full_disk_and_an_unrelated_folder(
    tmp_path: Path,
    small_study: StudyResult,
    monkeypatch: pytest.MonkeyPatch,
    full_disk: Callable[..., None],
) -> None:
    """``kincal study --out``: an unrelated non-empty folder exits 2 naming it before the study
    runs; a disk full part-way through the report exits 2 naming the folder, the previous
    report whole; never a traceback."""
    calls: list[int] = []

    def fake_run_study(cfg: Any, progress: Any = None) -> StudyResult:
        calls.append(1)
        return small_study

    monkeypatch.setattr("kincal.study.run_study", fake_run_study)  # imported when the command runs
    mine = _folder(tmp_path / "mine")
    res = runner.invoke(app, ["study", "--out", str(mine)])
    assert res.exit_code == 2, res.output
    assert str(mine) in res.output and "not a previous kincal study result" in res.output
    assert calls == [] and (mine / "keep.txt").read_text() == "mine"
    out = tmp_path / "report"
    write_report(small_study, out, dpi=20)
    before = _snapshot(out)
    full_disk(after=5)
    res = runner.invoke(app, ["study", "--out", str(out), "--dpi", "21", "--jobs", "1"])
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert str(out) in res.output and "no space left on device" in res.output
    assert _snapshot(out) == before and _leftovers(tmp_path) == []


# -- the other commands ------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["fifo", "symlink to a fifo", "character device", "folder"])
def test_design_out_special_file_exit_2(tmp_path: Path, case: str) -> None:
    """``kincal design arbitrary --out X`` with X a special file exits 2 naming it; X is
    untouched."""
    dst = SPECIAL[case][0](tmp_path / "d.csv")
    before = _snapshot(tmp_path)
    res = runner.invoke(
        app, ["design", "arbitrary", "--robot", "aria", "--out", str(dst), "--check-robots", "0"]
    )
    assert res.exit_code == 2, res.output
    assert str(dst) in res.output and SPECIAL[case][1] in res.output
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES])
def test_design_full_or_read_only_exit_2_and_neither_file_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, full_disk: Callable[..., None], code: int
) -> None:
    """A full disk (the figure's write fails after the CSV's) or a read-only folder: exit 2
    naming the path, neither the CSV nor the figure written (they are written as a set)."""
    out, fig = tmp_path / "d.csv", tmp_path / "d.png"
    if code == errno.ENOSPC:
        full_disk(after=1)
    else:

        def refuse(*args: Any, **kwargs: Any) -> Any:
            raise PermissionError(code, os.strerror(code))

        monkeypatch.setattr(_files.tempfile, "mkstemp", refuse)
    args = [
        "design",
        "arbitrary",
        "--robot",
        "aria",
        "--out",
        str(out),
        "--figure",
        str(fig),
        "--check-robots",
        "0",
    ]
    res = runner.invoke(app, args)
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert str(tmp_path) in res.output and "cannot write" in res.output
    assert list(tmp_path.iterdir()) == []


def test_design_evaluate_out_dir_refused_and_full_disk(
    tmp_path: Path, full_disk: Callable[..., None]
) -> None:
    """``kincal design evaluate --out-dir``: an unrelated non-empty folder exits 2 before the
    Monte Carlo; ENOSPC while writing the results exits 2 naming the folder, the previous
    results whole."""
    design = tmp_path / "t2.csv"
    assert runner.invoke(app, ["design", "arbitrary", "--robot", "aria", "--out", str(design),
                               "--check-robots", "0"]).exit_code == 0  # fmt: skip
    mine = _folder(tmp_path / "mine")
    small = ["--robots", "2", "--methods", "ols", "--region-poses", "10",
             "--workspace-poses", "10"]  # fmt: skip
    res = runner.invoke(
        app, ["design", "evaluate", str(design), "--robot", "aria", "--out-dir", str(mine), *small]
    )
    assert res.exit_code == 2, res.output
    assert str(mine) in res.output and "virtual robots" not in res.output
    assert (mine / "keep.txt").read_text() == "mine" and len(list(mine.iterdir())) == 1
    ev = tmp_path / "ev"
    _files.write_folder(ev, [("evaluation.json", "{}\n")], "design evaluate")
    before = _snapshot(ev)
    full_disk(after=0)
    res = runner.invoke(
        app, ["design", "evaluate", str(design), "--robot", "aria", "--out-dir", str(ev), *small]
    )
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert str(ev) in res.output and "no space left on device" in res.output
    assert _snapshot(ev) == before and _leftovers(tmp_path) == []


def test_export_out_and_into_errors_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, full_disk: Callable[..., None]
) -> None:
    """``kincal export --out`` to a FIFO, to a missing folder and on a full disk, and
    ``--into`` a URDF in a read-only folder: exit 2 naming the path, nothing written."""
    fifo = _fifo(tmp_path / "m.yaml")
    for dst, match in ((fifo, "FIFO"), (tmp_path / "no" / "m.yaml", "does not exist")):
        res = runner.invoke(app, ["export", "--robot", "aria", "--out", str(dst)])
        assert res.exit_code == 2, res.output
        assert str(dst) in res.output and match in res.output
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and not (tmp_path / "no").exists()
    urdf = tmp_path / "arm.urdf"
    res = runner.invoke(app, ["export", "--robot", "aria", "--format", "urdf", "--out", str(urdf)])
    assert res.exit_code == 0, res.output
    before = _snapshot(tmp_path)

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    with monkeypatch.context() as m:
        m.setattr(_files.tempfile, "mkstemp", refuse)
        joints = ",".join(f"arm_joint_{k}" for k in range(1, 7))
        res = runner.invoke(app, ["export", "--robot", "aria", "--into", str(urdf),
                                  "--joints", joints])  # fmt: skip
    assert res.exit_code == 2, res.output
    assert str(urdf) in res.output and "read-only file system" in res.output
    full_disk(after=0)
    res = runner.invoke(app, ["export", "--robot", "aria", "--out", str(urdf)])
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert str(urdf) in res.output and "no space left on device" in res.output
    assert _snapshot(tmp_path) == before


def _motive_files(tmp_path: Path) -> tuple[Path, Path]:
    """A Motive take (a static base, a probe holding three poses) and its joints file."""
    rate, hold = 100.0, 150
    p_holds = np.array([[0.40, 0.20, 0.10], [0.45, 0.25, 0.10], [0.50, 0.20, 0.15]])
    moves = [np.linspace(p_holds[k], p_holds[k + 1], 50) for k in range(2)]
    probe = np.concatenate([np.repeat(p_holds[0][None], hold, 0), moves[0],
                            np.repeat(p_holds[1][None], hold, 0), moves[1],
                            np.repeat(p_holds[2][None], hold, 0)])  # fmt: skip
    F = probe.shape[0]
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (F, 1))
    take = MotiveTake(
        time=np.arange(F) / rate,
        rigid_bodies=(
            MotiveRigidBody(
                name="base", positions=np.tile([0.1, 0.0, -0.2], (F, 1)), quat_wxyz=quat
            ),
            MotiveRigidBody(name="probe", positions=probe, quat_wxyz=quat),
        ),
        frame_rate=rate,
    )
    take_path = tmp_path / "take.csv"
    write_motive_csv(take_path, take, length_units="Millimeters", decimals=6)
    q = np.random.default_rng(3).uniform(-1.0, 1.0, (3, 6))
    joints = tmp_path / "joints.csv"
    rows = [",".join(f"q{j}_rad" for j in range(1, 7))]
    rows += [",".join(repr(float(x)) for x in r) for r in q]
    joints.write_text("\n".join(rows) + "\n")
    return take_path, joints


def test_import_motive_out_errors_exit_2(tmp_path: Path, full_disk: Callable[..., None]) -> None:
    """``kincal import motive --out``: a symlink to a FIFO, a missing folder (checked before
    the import) and a full disk: exit 2 naming the path, nothing written."""
    take, joints = _motive_files(tmp_path)
    base = ["import", "motive", str(take), "--robot", "aria", "--base", "base", "--probe", "probe",
            "--joints", str(joints), "--up-axis", "z", "--out"]  # fmt: skip
    ok = tmp_path / "ok.csv"
    assert runner.invoke(app, [*base, str(ok)]).exit_code == 0
    link = _symlink_to_fifo(tmp_path / "link.csv")
    before = _snapshot(tmp_path)
    for dst, match in ((link, "symbolic link"), (tmp_path / "no" / "d.csv", "does not exist")):
        res = runner.invoke(app, [*base, str(dst)])
        assert res.exit_code == 2, res.output
        assert str(dst) in res.output and match in res.output
    full_disk(after=0)
    res = runner.invoke(app, [*base, str(ok)])
    assert res.exit_code == 2, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    assert str(ok) in res.output and "no space left on device" in res.output
    assert _snapshot(tmp_path) == before


class _FakeBagImport:
    """What ``import_bag`` returns, for a bag of three static poses (the reader is tested in
    tests/io/test_rosbag.py; here only the write)."""

    def __init__(self) -> None:
        q = np.random.default_rng(4).uniform(-1.0, 1.0, (3, 6))
        self.dataset = Dataset(q=q, T=forward_kinematics(aria(), q))

    def csv_columns(self) -> dict[str, Any]:
        return {}

    def summary(self) -> str:
        return "3 static poses"


@pytest.fixture
def fake_bag(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    pytest.importorskip("rosbags")
    monkeypatch.setattr("kincal.io.rosbag.import_bag", lambda *a, **k: _FakeBagImport())
    yield


def test_import_bag_out_errors_exit_2(
    tmp_path: Path, fake_bag: None, full_disk: Callable[..., None]
) -> None:
    """``kincal import bag --out``: a character device, a missing folder and a full disk:
    exit 2 naming the path, nothing written."""
    base = [
        "import",
        "bag",
        str(tmp_path / "x.bag"),
        "--robot",
        "aria",
        "--pose",
        "/probe",
        "--out",
    ]
    ok = tmp_path / "ok.csv"
    res = runner.invoke(app, [*base, str(ok)])
    assert res.exit_code == 0, res.output
    dev = _char_device(tmp_path / "dev")
    before = _snapshot(tmp_path)
    for dst, match in ((dev, "character device"), (tmp_path / "no" / "d.csv", "does not exist")):
        res = runner.invoke(app, [*base, str(dst)])
        assert res.exit_code == 2, res.output
        assert str(dst) in res.output and match in res.output
    full_disk(after=0)
    res = runner.invoke(app, [*base, str(ok)])
    assert res.exit_code == 2, res.output
    assert str(ok) in res.output and "no space left on device" in res.output
    assert _snapshot(tmp_path) == before
