"""Measured data: joint values and measured tool poses, with provenance; the dataset CSV.

CSV format (README, "Dataset CSV"): one row per measurement, a header naming every column with
its unit.

* joints ``q1_rad .. qn_rad`` or ``q1_deg .. qn_deg`` (prismatic joints ``_m`` / ``_mm``);
* position ``x_m, y_m, z_m`` or ``x_mm, y_mm, z_mm``;
* orientation ``roll_rad, pitch_rad, yaw_rad`` or ``roll_deg, ...`` (``R = Rz(yaw) Ry(pitch)
  Rx(roll)``) or a quaternion ``qw, qx, qy, qz``; none for position-only data;
* optional ``id``; the acquisition provenance columns of :data:`PROVENANCE_COLUMNS` are
  read silently; any other column is ignored with a warning naming it.

Every bad cell is reported (file, line, column), not only the first. Lines end in LF, CRLF or
(a whole file) CR; a CR inside a line, a NUL character or a malformed quoted cell is refused
with its line and column; cells may be of any length.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal._files import write_text
from kincal.errors import InputError
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.spatial import (
    matrix_from_quat_wxyz,
    matrix_from_rpy_zyx,
    quat_wxyz_from_matrix,
    rpy_zyx_from_matrix,
)

__all__ = [
    "PROVENANCE_COLUMNS",
    "Dataset",
    "DatasetWarning",
    "number_cell",
    "read_csv",
    "write_csv",
]

Array = NDArray[np.float64]

_MAX_LISTED = 50

#: Provenance columns written by ``kincal import bag`` and ``kincal acquire`` (SI units in the
#: names); they are read without a warning and not used by the identification.
PROVENANCE_COLUMNS = frozenset(
    {
        "slot", "t_s", "t_joints_s", "t_pose_s", "clock_offset_s", "n_joint_samples",
        "n_pose_samples", "joint_spread_max_rad", "position_spread_max_m",
        "rotation_spread_rad", "target_position_error_m", "target_rotation_error_rad",
    }
)  # fmt: skip


class DatasetWarning(UserWarning):
    """A dataset column was ignored."""


@dataclass(frozen=True, eq=False)
class Dataset:
    """Joint values and measured tool poses.

    Attributes
    ----------
    q : ndarray, shape (N, n)
        Joint values [rad, m].
    T : ndarray, shape (N, 4, 4)
        Measured tool poses ``T_base_tool`` [m]; the rotation is identity when
        ``has_orientation`` is False.
    has_orientation : bool
        False for position-only data: only the position rows are used.
    ids : tuple of str, optional
        Per-row ids (repeated ids mark repeated visits of one commanded pose).
    lines : tuple of int, optional
        CSV line of each row (1-based, header is line 1).
    source : str, optional
        File the data came from.
    sha256 : str, optional
        sha256 of that file.
    """

    q: Array
    T: Array
    has_orientation: bool = True
    ids: tuple[str, ...] | None = None
    lines: tuple[int, ...] | None = None
    source: str | None = None
    sha256: str | None = None

    def __post_init__(self) -> None:
        q = np.array(self.q, dtype=np.float64)
        T = np.array(self.T, dtype=np.float64)
        if q.ndim != 2:
            raise ValueError(f"q: expected shape (N, n), got {q.shape}")
        if T.shape != (q.shape[0], 4, 4):
            raise ValueError(f"T: expected shape ({q.shape[0]}, 4, 4), got {T.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(T))):
            raise ValueError("q, T: every value must be finite")
        for name, seq in (("ids", self.ids), ("lines", self.lines)):
            if seq is not None and len(seq) != q.shape[0]:
                raise ValueError(f"{name}: expected {q.shape[0]} entries, got {len(seq)}")
        q.setflags(write=False)
        T.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "T", T)
        if self.ids is not None:
            object.__setattr__(self, "ids", tuple(str(i) for i in self.ids))
        if self.lines is not None:
            object.__setattr__(self, "lines", tuple(int(i) for i in self.lines))

    def __len__(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joint columns."""
        return int(self.q.shape[1])

    def row_label(self, k: int) -> str:
        """How row ``k`` is named in messages: its CSV line and id where known."""
        parts = []
        if self.lines is not None:
            parts.append(f"line {self.lines[k]}")
        else:
            parts.append(f"row {k}")
        if self.ids is not None:
            parts.append(f"id {self.ids[k]!r}")
        return ", ".join(parts)

    def subset(self, rows: ArrayLike) -> Dataset:
        """The rows given by an index or boolean array."""
        idx = np.arange(len(self))[np.asarray(rows)]
        return Dataset(
            q=self.q[idx], T=self.T[idx], has_orientation=self.has_orientation,
            ids=None if self.ids is None else tuple(self.ids[i] for i in idx),
            lines=None if self.lines is None else tuple(self.lines[i] for i in idx),
            source=self.source, sha256=self.sha256,
        )  # fmt: skip

    @classmethod
    def simulate(cls, robot: Robot, q: ArrayLike, *, ids: Sequence[str] | None = None) -> Dataset:
        """Exact (noise-free) measurements of ``robot`` at joint values ``q``."""
        qa = robot.check_joints(q)
        return cls(q=qa, T=forward_kinematics(robot, qa), ids=None if ids is None else tuple(ids))


# ----------------------------------------------------------------------------------------
# CSV
_UNIT_SCALE = {"rad": 1.0, "deg": math.pi / 180.0, "m": 1.0, "mm": 1e-3}
_QUAT = ("qw", "qx", "qy", "qz")
_STEMS = re.compile(r"^(q\d+|x|y|z|roll|pitch|yaw)(?:_(.*))?$")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def number_cell(cell: str, line: int, column: str, problems: list[str]) -> float:
    """A CSV cell as a finite float; otherwise NaN, with the problem (line, column) appended."""
    text = cell.strip()
    if text == "":
        problems.append(f"line {line}, column {column!r}: empty cell")
        return math.nan
    try:
        v = float(text)
    except ValueError:
        problems.append(f"line {line}, column {column!r}: not a number: {_clip(text)}")
        return math.nan
    if not math.isfinite(v):
        problems.append(f"line {line}, column {column!r}: not finite: {_clip(text)}")
        return math.nan
    return v


def _clip(text: str, size: int = 40) -> str:
    """``repr(text)``, cut to about ``size`` characters (a 200,000-character cell stays readable)."""
    return repr(text) if len(text) <= size else f"{text[:size]!r}... ({len(text)} characters)"


def _physical_lines(text: str) -> list[str]:
    """The lines of ``text``: split at LF (a CRLF's CR dropped), or at CR in a CR-only file."""
    if "\n" not in text and "\r" in text:
        return text.rstrip("\r").split("\r")  # classic Mac line endings
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return [ln[:-1] if ln.endswith("\r") else ln for ln in lines]


def _cells(line: str) -> list[str]:
    """The cells of one CSV line (RFC 4180 quoting, a quoted cell may not span lines).

    Raises ``ValueError`` with the 0-based cell index as its second argument.
    """
    if '"' not in line:
        return line.split(",")
    cells: list[str] = []
    i, n = 0, len(line)
    while True:
        if i < n and line[i] == '"':
            parts = []
            i += 1
            while True:
                j = line.find('"', i)
                if j < 0:
                    raise ValueError("a quoted cell is not closed on its line", len(cells))
                parts.append(line[i:j])
                if line.startswith('""', j):
                    parts.append('"')
                    i = j + 2
                    continue
                i = j + 1
                break
            if i < n and line[i] != ",":
                raise ValueError("text after the closing quote of a cell", len(cells))
            cells.append("".join(parts))
        else:
            j = line.find(",", i)
            cell = line[i:] if j < 0 else line[i:j]
            if '"' in cell:
                raise ValueError("a quote inside an unquoted cell", len(cells))
            cells.append(cell)
            i = n if j < 0 else j
        if i >= n:
            return cells
        i += 1  # the comma
        if i == n:
            cells.append("")
            return cells


def _rows(text: str, file: str) -> list[tuple[int, list[str]]]:
    """Every line with its 1-based number and its cells; bad lines refused with line and column."""
    problems: list[str] = []
    rows = []
    header: list[str] | None = None

    def where(line: int, index: int, names: list[str] | None) -> str:
        name = names[index].strip() if names is not None and index < len(names) else ""
        return f"line {line}, column {name!r}" if name else f"line {line}, cell {index + 1}"

    for number, raw in enumerate(_physical_lines(text), start=1):
        line = raw.replace("\r", "").replace("\x00", "")
        try:
            row: list[str] | None = _cells(line)
        except ValueError as exc:
            problems.append(f"{where(number, exc.args[1], header)}: not valid CSV: {exc.args[0]}")
            row = None
        if header is None and row is not None and any(c.strip() for c in row):
            header = row
        for char, what in (("\r", "a carriage return (CR) inside the line; save the file "
                            "with LF or CRLF line endings"),
                           ("\x00", "a NUL character (a binary file?)")):  # fmt: skip
            if char in raw:
                index = raw[: raw.index(char)].count(",")
                problems.append(f"{where(number, index, header)}: {what}")
        if row is not None:
            rows.append((number, row))
    if problems:
        raise _fail(file, problems, f"{len(problems)} line(s) that are not valid CSV")
    return rows


def read_csv(path: str | os.PathLike[str], robot: Robot) -> Dataset:
    """Read a dataset CSV for ``robot``, validating every cell.

    Raises
    ------
    InputError
        Naming the file, and every bad line and column (``problems``).
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read dataset: {exc.strerror}", file=str(p)) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc}", file=str(p)) from None
    return _parse(text, robot, file=str(p), sha256=_sha256(raw))


def _fail(file: str, problems: list[str], summary: str | None = None) -> InputError:
    shown = problems[:_MAX_LISTED]
    more = len(problems) - len(shown)
    body = "\n  ".join(shown) + (f"\n  ... and {more} more" if more > 0 else "")
    head = summary or f"{len(problems)} problem(s) in the dataset"
    return InputError(f"{head}:\n  {body}", file=file, problems=problems)


def _parse(text: str, robot: Robot, *, file: str, sha256: str | None) -> Dataset:
    # drop fully empty lines, keep line numbers
    numbered = [(i, r) for i, r in _rows(text, file) if any(c.strip() for c in r)]
    if not numbered:
        raise InputError("empty file: a header line is required", file=file)
    header_line, header = numbered[0]
    names = [h.strip() for h in header]
    problems: list[str] = []
    seen: dict[str, int] = {}
    for h in names:
        seen[h] = seen.get(h, 0) + 1
    for h, c in seen.items():
        if c > 1:
            problems.append(f"line {header_line}: column {h!r} appears {c} times")
        if h == "":
            problems.append(f"line {header_line}: a column has no name")
    n = robot.n_joints
    joint_cols: dict[int, tuple[str, float]] = {}
    pos_cols: dict[str, tuple[str, float]] = {}
    rpy_cols: dict[str, tuple[str, float]] = {}
    ignored: list[str] = []
    for h in names:
        if h in _QUAT or h == "id" or h == "" or h in PROVENANCE_COLUMNS:
            continue
        m = _STEMS.match(h)
        if not m:
            if h.startswith("q") and h[1:2].isdigit():
                problems.append(f"line {header_line}: column {h!r}: expected qI_rad/qI_deg")
            else:
                ignored.append(h)
            continue
        stem, unit = m.group(1), m.group(2)
        if unit is None:
            problems.append(
                f"line {header_line}: column {h!r} has no unit; write {stem}_rad, {stem}_deg, "
                f"{stem}_m or {stem}_mm as fits"
            )
            continue
        if stem.startswith("q"):
            j = int(stem[1:])
            allowed = (
                ("rad", "deg")
                if 1 <= j <= n and robot.joint_types[j - 1] == "revolute"
                else ("m", "mm")
            )
            if j < 1 or unit not in ("rad", "deg", "m", "mm"):
                problems.append(f"line {header_line}: column {h!r}: unknown unit {unit!r}")
                continue
            if j <= n and unit not in allowed:
                problems.append(
                    f"line {header_line}: column {h!r}: joint {j} is {robot.joint_types[j - 1]},"
                    f" expected unit {' or '.join(allowed)}"
                )
                continue
            if j in joint_cols:
                problems.append(
                    f"line {header_line}: joint {j} is given twice ({joint_cols[j][0]!r}, {h!r})"
                )
                continue
            joint_cols[j] = (h, _UNIT_SCALE[unit])
        elif stem in ("x", "y", "z"):
            if unit not in ("m", "mm"):
                problems.append(f"line {header_line}: column {h!r}: expected unit m or mm")
                continue
            if stem in pos_cols:
                problems.append(f"line {header_line}: position {stem} is given twice")
                continue
            pos_cols[stem] = (h, _UNIT_SCALE[unit])
        else:
            if unit not in ("rad", "deg"):
                problems.append(f"line {header_line}: column {h!r}: expected unit rad or deg")
                continue
            if stem in rpy_cols:
                problems.append(f"line {header_line}: angle {stem} is given twice")
                continue
            rpy_cols[stem] = (h, _UNIT_SCALE[unit])
    if joint_cols:
        k = max(joint_cols)
        if k != n or len(joint_cols) != n:
            missing = [f"q{j}" for j in range(1, n + 1) if j not in joint_cols]
            extra = [joint_cols[j][0] for j in joint_cols if j > n]
            msg = f"line {header_line}: the model {robot.name!r} has {n} joints"
            if missing:
                msg += f"; missing joint column(s) {', '.join(m + '_rad' for m in missing)}"
            if extra:
                msg += f"; joint column(s) beyond the model: {', '.join(extra)}"
            problems.append(msg)
    else:
        problems.append(f"line {header_line}: no joint columns (q1_rad .. q{n}_rad or q1_deg ..)")
    for s in ("x", "y", "z"):
        if s not in pos_cols:
            problems.append(f"line {header_line}: missing position column {s}_m (or {s}_mm)")
    has_quat = [c for c in _QUAT if c in names]
    if rpy_cols and has_quat:
        problems.append(f"line {header_line}: give either roll/pitch/yaw or qw/qx/qy/qz, not both")
    if rpy_cols and len(rpy_cols) != 3:
        problems.append(
            f"line {header_line}: missing orientation column(s) "
            + ", ".join(f"{s}_rad" for s in ("roll", "pitch", "yaw") if s not in rpy_cols)
        )
    if has_quat and len(has_quat) != 4:
        problems.append(
            f"line {header_line}: missing quaternion column(s) {', '.join(c for c in _QUAT if c not in names)}"
        )
    if problems:
        raise _fail(file, problems, "bad header")
    if ignored:
        warnings.warn(
            f"{file}: ignoring column(s) {', '.join(repr(c) for c in ignored)}",
            DatasetWarning,
            stacklevel=3,
        )
    col_index = {h: i for i, h in enumerate(names)}
    numeric = [joint_cols[j][0] for j in range(1, n + 1)] + [pos_cols[s][0] for s in "xyz"]
    if rpy_cols:
        numeric += [rpy_cols[s][0] for s in ("roll", "pitch", "yaw")]
    elif has_quat:
        numeric += list(_QUAT)
    data_rows = numbered[1:]
    if not data_rows:
        raise InputError("no data rows after the header", file=file)
    vals = np.full((len(data_rows), len(numeric)), np.nan)
    ids: list[str] = []
    lines: list[int] = []
    for r, (line, row) in enumerate(data_rows):
        lines.append(line)
        if len(row) != len(names):
            problems.append(f"line {line}: {len(row)} cells, the header has {len(names)}")
            ids.append("")
            continue
        for c, h in enumerate(numeric):
            vals[r, c] = number_cell(row[col_index[h]], line, h, problems)
        ids.append(row[col_index["id"]].strip() if "id" in col_index else str(r))
    if problems:
        raise _fail(file, problems)
    q = vals[:, :n] * np.array([joint_cols[j][1] for j in range(1, n + 1)])
    xyz = vals[:, n : n + 3] * np.array([pos_cols[s][1] for s in "xyz"])
    N = len(data_rows)
    has_orientation = bool(rpy_cols or has_quat)
    if rpy_cols:
        rpy = vals[:, n + 3 : n + 6] * np.array([rpy_cols[s][1] for s in ("roll", "pitch", "yaw")])
        R = matrix_from_rpy_zyx(rpy)
    elif has_quat:
        quat = vals[:, n + 3 : n + 7]
        norm = np.linalg.norm(quat, axis=1)
        for rq in np.nonzero(np.abs(norm - 1.0) > 1e-3)[0]:
            problems.append(
                f"line {lines[rq]}, columns qw..qz: quaternion norm {norm[rq]:.6g} is not 1 (tolerance 1e-3)"
            )
        R = matrix_from_quat_wxyz(np.where(norm[:, None] > 0, quat, [1.0, 0, 0, 0]))
    else:
        R = np.broadcast_to(np.eye(3), (N, 3, 3))
    # joint limits
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    for j in range(n):
        h = joint_cols[j + 1][0]
        bad = np.nonzero((q[:, j] < lo[j] - 1e-9) | (q[:, j] > hi[j] + 1e-9))[0]
        if bad.size == 0:
            continue
        hint = ""
        if h.endswith("_rad") and np.max(np.abs(q[:, j])) > 2 * math.pi + 1e-6:
            hint = f" (degrees given as radians? name the column q{j + 1}_deg)"
        for r in bad[:_MAX_LISTED]:
            unit = "rad" if robot.joint_types[j] == "revolute" else "m"
            problems.append(
                f"line {lines[r]}, column {h!r}: {q[r, j]:.6g} {unit} is outside the joint "
                f"limits [{lo[j]:.6g}, {hi[j]:.6g}]{hint}"
            )
    # reach, unless the base frame is identified (then the data may be in a camera frame)
    if not robot.identify_mask[5 * n : 5 * n + 3].any():
        reach = _reach(robot)
        dist = np.linalg.norm(xyz - robot.base[:3], axis=1)
        bad = np.nonzero(dist > 1.5 * reach + 0.1)[0]
        if bad.size:
            hint = ""
            # the whole data set in millimetres, not one stray row
            if np.median(dist) > 1.5 * reach + 0.1 and np.all(dist / 1000.0 < 1.5 * reach + 0.1):
                hint = " (mm given as m? name the columns x_mm, y_mm, z_mm)"
            for r in bad[:_MAX_LISTED]:
                problems.append(
                    f"line {lines[r]}, columns x/y/z: position {dist[r]:.6g} m from the base is beyond "
                    f"the arm's reach (~{reach:.3g} m){hint}"
                )
    if problems:
        raise _fail(file, problems)
    T = np.zeros((N, 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = xyz
    T[:, 3, 3] = 1.0
    return Dataset(q=q, T=T, has_orientation=has_orientation, ids=tuple(ids), lines=tuple(lines),
                   source=file, sha256=sha256)  # fmt: skip


def _reach(robot: Robot) -> float:
    """Upper bound of the distance from the base origin to the tool point [m]."""
    L = robot.links
    prismatic = ~robot.revolute
    stroke = np.sum(np.max(np.abs(robot.limits[prismatic]), axis=1)) if prismatic.any() else 0.0
    return float(
        np.sum(np.abs(L[:, 1]) + np.abs(L[:, 2])) + np.linalg.norm(robot.tool[:3]) + stroke
    )


def dataset_to_csv_text(
    dataset: Dataset,
    robot: Robot | None = None,
    *,
    degrees: bool = False,
    mm: bool = False,
    orientation: str = "rpy",
    extra: Mapping[str, ArrayLike] | None = None,
) -> str:
    """CSV text of a dataset (full float precision)."""
    n = dataset.n_joints
    revolute = np.ones(n, dtype=bool) if robot is None else robot.revolute
    ang_u, len_u = ("deg", "mm") if (degrees or mm) else ("rad", "m")
    ang_u = "deg" if degrees else "rad"
    len_u = "mm" if mm else "m"
    ang_s = 180.0 / math.pi if degrees else 1.0
    len_s = 1e3 if mm else 1.0
    header = ["id"]
    header += [f"q{j + 1}_{ang_u if revolute[j] else len_u}" for j in range(n)]
    header += [f"{s}_{len_u}" for s in "xyz"]
    cols = [dataset.q[:, j] * (ang_s if revolute[j] else len_s) for j in range(n)]
    cols += [dataset.T[:, j, 3] * len_s for j in range(3)]
    if dataset.has_orientation:
        if orientation == "rpy":
            header += [f"{s}_{ang_u}" for s in ("roll", "pitch", "yaw")]
            rpy = rpy_zyx_from_matrix(dataset.T[:, :3, :3]) * ang_s
            cols += [rpy[:, j] for j in range(3)]
        elif orientation == "quat":
            header += list(_QUAT)
            qu = quat_wxyz_from_matrix(dataset.T[:, :3, :3])
            cols += [qu[:, j] for j in range(4)]
        else:
            raise ValueError(f"orientation: expected 'rpy' or 'quat', got {orientation!r}")
    if extra:
        for k, v in extra.items():
            header.append(k)
            cols.append(np.asarray(v, dtype=np.float64))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    ids = dataset.ids if dataset.ids is not None else tuple(str(i) for i in range(len(dataset)))
    for row in range(len(dataset)):
        w.writerow([ids[row], *(repr(float(c[row])) for c in cols)])
    return buf.getvalue()


def write_csv(
    path: str | os.PathLike[str],
    dataset: Dataset,
    robot: Robot | None = None,
    *,
    degrees: bool = False,
    mm: bool = False,
    orientation: str = "rpy",
    extra: Mapping[str, ArrayLike] | None = None,
) -> None:
    """Write a dataset CSV atomically; the options are those of :func:`dataset_to_csv_text`."""
    text = dataset_to_csv_text(
        dataset, robot, degrees=degrees, mm=mm, orientation=orientation, extra=extra
    )
    write_text(path, text)
