"""Measured data: joint values and measured tool poses, with provenance; the dataset CSV.

CSV format (README, "Dataset CSV"): one row per measurement, a header naming every column with
its unit.

* joints by position ``q1_rad .. qn_rad`` or ``q1_deg .. qn_deg``, or by the model's joint
  names ``<joint name>_rad`` / ``_deg`` (prismatic joints ``_m`` / ``_mm``); one form per file,
  every joint exactly once;
* position ``x_m, y_m, z_m`` or ``x_mm, y_mm, z_mm``;
* orientation ``roll_rad, pitch_rad, yaw_rad`` or ``roll_deg, ...`` (``R = Rz(yaw) Ry(pitch)
  Rx(roll)``) or a quaternion ``qw, qx, qy, qz``; none for position-only data;
* or, instead of the position and orientation, several measured points per row: markers
  ``m1_x_m, m1_y_m, m1_z_m, m2_x_m, ..`` (or ``_mm``, per column), marker 1 the tool point,
  the others points fixed on the same end-effector body at unknown offsets (identified by
  :func:`kincal.markers.identify_markers`); a marker whose three cells are empty is occluded
  in that row (docs/conventions.md, "Several markers per row");
* or, beside the pose (body 1, the tool frame), more full-pose bodies per row: ``b2_x_m,
  b2_y_m, b2_z_m`` with ``b2_roll_rad ..`` or ``b2_qw ..``, then ``b3_`` .., bodies at unknown
  6-D offsets from the tool frame (identified by :func:`kincal.markers.identify_markers`); a
  body whose cells are all empty (body 1 too) is missing in that row (docs/conventions.md,
  "Several bodies per row"); not together with markers;
* optionally a reference body's pose in the same frame, ``ref_x_m ..`` with ``ref_roll_rad ..``
  or ``ref_qw ..``: the measurement used is then ``T_ref^-1 @ T_meas`` (each marker
  ``T_ref^-1 @ m_k``, each body ``T_ref^-1 @ T_k``);
* optional ``id``; the acquisition provenance columns of :data:`PROVENANCE_COLUMNS` are
  read silently; any other column is ignored with a warning naming it;
* before the header, any number of comment lines starting with ``#`` (the writers of
  ``kincal import`` and ``kincal acquire`` record the robot there, :func:`robot_comment`);
  they are skipped (:func:`csv_comments` returns them), and the dataset's ``sha256`` stays
  that of the whole file. A ``#`` line after the header is a data line as any other.

Every bad cell is reported (file, line, column), not only the first: among them a roll, pitch
or yaw of more than a full turn (degrees in a ``_rad`` column, say). Joint values beyond the
limits by at most :func:`joint_limit_tolerance` are read as given with a :class:`DatasetWarning`;
so are rows equal to an earlier row in every value, to 1e-9 (a row written twice would count
one measurement twice and make the standard errors too small).
Lines end in LF, CRLF or (a whole file) CR; a CR inside a line, a NUL character or a malformed
quoted cell is refused with its line and column; cells may be of any length.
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

from kincal._checks import choice, float_array
from kincal._files import write_text
from kincal.errors import InputError
from kincal.kinematics import forward_kinematics
from kincal.model import Robot
from kincal.spatial import (
    invert_transform,
    matrix_from_quat_wxyz,
    matrix_from_rpy_zyx,
    quat_wxyz_from_matrix,
    rpy_zyx_from_matrix,
    transform_from_rotation_translation,
)

__all__ = [
    "LIMIT_TOLERANCE_FRACTION",
    "LIMIT_TOLERANCE_M",
    "LIMIT_TOLERANCE_RAD",
    "MAX_BODIES",
    "MAX_MARKERS",
    "PROVENANCE_COLUMNS",
    "SAME_ROW_TOLERANCE",
    "Dataset",
    "DatasetWarning",
    "csv_comments",
    "dataset_to_csv_text",
    "joint_limit_tolerance",
    "number_cell",
    "other_separator",
    "read_csv",
    "robot_comment",
    "shared_rows",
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
    """Read as given, but worth a look: a column was ignored, joint values lie slightly beyond
    the limits, a row repeats an earlier one in every value, or the file's robot line names
    another robot than the model's."""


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
    markers : ndarray, shape (N, K, 3), optional
        Several measured points per row (``m1_x_m ..``): marker ``k`` (0-based here, ``m{k+1}``
        in the CSV) in the measurement frame [m], NaN where occluded. Marker 1 is the tool
        point, so ``T[:, :3, 3]`` is marker 1 (NaN where it is occluded) and the data are
        position-only (``has_orientation`` False). Identified by
        :func:`kincal.markers.identify_markers`; :func:`kincal.identification.identify` refuses
        such a dataset.
    bodies : ndarray, shape (N, K, 4, 4), optional
        Several measured full poses per row (the pose columns and ``b2_x_m ..``): body ``k``
        (0-based here, ``b{k+1}`` in the CSV) in the measurement frame [m], NaN where it is
        missing in a row. Body 1 is the tool frame, so ``T`` is body 1 (NaN where it is
        missing); bodies 2..K sit at unknown 6-D offsets from the tool frame
        (docs/conventions.md, "Several bodies per row"). Identified by
        :func:`kincal.markers.identify_markers`; :func:`kincal.identification.identify` refuses
        such a dataset. Not together with ``markers``.
    """

    q: Array
    T: Array
    has_orientation: bool = True
    ids: tuple[str, ...] | None = None
    lines: tuple[int, ...] | None = None
    source: str | None = None
    sha256: str | None = None
    markers: Array | None = None
    bodies: Array | None = None

    def __post_init__(self) -> None:
        q = np.array(self.q, dtype=np.float64)
        T = np.array(self.T, dtype=np.float64)
        if q.ndim != 2:
            raise ValueError(f"q: expected shape (N, n), got {q.shape}")
        if T.shape != (q.shape[0], 4, 4):
            raise ValueError(f"T: expected shape ({q.shape[0]}, 4, 4), got {T.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError("q, T: every value must be finite")
        if self.markers is not None and self.bodies is not None:
            raise ValueError("markers, bodies: give several points or several poses per row, "
                             "not both")  # fmt: skip
        if self.bodies is not None:
            B = np.array(self.bodies, dtype=np.float64)
            if B.ndim != 4 or B.shape[0] != q.shape[0] or B.shape[2:] != (4, 4) or B.shape[1] < 1:
                raise ValueError(f"bodies: expected shape ({q.shape[0]}, K, 4, 4), got {B.shape}")
            here: NDArray[np.bool_] = np.all(np.isfinite(B), axis=(2, 3))
            if np.any(np.any(np.isfinite(B), axis=(2, 3)) & ~here):
                raise ValueError(
                    "bodies: a body pose is given (finite) or missing (NaN) as a whole"
                )
            if not np.all(here.any(axis=1)):
                raise ValueError("bodies: every row needs at least one measured body")
            if not self.has_orientation:
                raise ValueError("bodies: body data are full poses (has_orientation True)")
            if not np.array_equal(np.isfinite(T).all(axis=(1, 2)), here[:, 0]) or not np.allclose(
                    T[here[:, 0]], B[here[:, 0], 0], rtol=0.0, atol=1e-12):  # fmt: skip
                raise ValueError("T: with bodies, T is body 1 where it is measured, NaN elsewhere")
            B.setflags(write=False)
            object.__setattr__(self, "bodies", B)
        elif self.markers is None:
            if not np.all(np.isfinite(T)):
                raise ValueError("q, T: every value must be finite")
        else:
            M = np.array(self.markers, dtype=np.float64)
            if M.ndim != 3 or M.shape[0] != q.shape[0] or M.shape[2] != 3 or M.shape[1] < 1:
                raise ValueError(f"markers: expected shape ({q.shape[0]}, K, 3), got {M.shape}")
            seen: NDArray[np.bool_] = np.all(np.isfinite(M), axis=2)
            if np.any(np.any(np.isfinite(M), axis=2) & ~seen):
                raise ValueError("markers: a marker is given (finite) or occluded (NaN) as a whole")
            if not np.all(seen.any(axis=1)):
                raise ValueError("markers: every row needs at least one visible marker")
            if self.has_orientation:
                raise ValueError("markers: marker data are position-only (has_orientation False)")
            # T is marker 1 (NaN where it is occluded), with identity rotation
            if not (np.all(np.isfinite(T[seen[:, 0]])) and np.allclose(
                    T[seen[:, 0], :3, 3], M[seen[:, 0], 0], rtol=0.0, atol=1e-12)):  # fmt: skip
                raise ValueError("T: with markers, T[:, :3, 3] is marker 1 where it is visible")
            M.setflags(write=False)
            object.__setattr__(self, "markers", M)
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

    @property
    def n_markers(self) -> int:
        """Number of markers ``m1 .. mK`` per row (0 without markers)."""
        return 0 if self.markers is None else int(self.markers.shape[1])

    @property
    def n_bodies(self) -> int:
        """Number of measured bodies ``1 .. K`` per row with ``bodies`` (0 without)."""
        return 0 if self.bodies is None else int(self.bodies.shape[1])

    @classmethod
    def from_bodies(
        cls, q: ArrayLike, bodies: ArrayLike, *, ids: Sequence[str] | None = None,
        lines: Sequence[int] | None = None, source: str | None = None, sha256: str | None = None,
    ) -> Dataset:  # fmt: skip
        """A dataset of several bodies: joints (N, n) and body poses (N, K, 4, 4) [m], NaN = missing.

        Body 1 (index 0) is the tool frame; ``T`` is set to it (NaN where it is missing).
        """
        B = np.array(bodies, dtype=np.float64)
        if B.ndim != 4 or B.shape[2:] != (4, 4):
            raise ValueError(f"bodies: expected shape (N, K, 4, 4), got {B.shape}")
        qa = np.array(q, dtype=np.float64)
        return cls(q=qa, T=B[:, 0].copy(), has_orientation=True,
                   ids=None if ids is None else tuple(ids),
                   lines=None if lines is None else tuple(lines), source=source, sha256=sha256,
                   bodies=B)  # fmt: skip

    @classmethod
    def from_markers(
        cls, q: ArrayLike, markers: ArrayLike, *, ids: Sequence[str] | None = None,
        lines: Sequence[int] | None = None, source: str | None = None, sha256: str | None = None,
    ) -> Dataset:  # fmt: skip
        """A marker dataset: joint values (N, n) and marker points (N, K, 3) [m], NaN = occluded."""
        M = np.array(markers, dtype=np.float64)
        if M.ndim != 3 or M.shape[2] != 3:
            raise ValueError(f"markers: expected shape (N, K, 3), got {M.shape}")
        T = np.tile(np.eye(4), (M.shape[0], 1, 1))
        T[:, :3, 3] = M[:, 0]
        qa = np.array(q, dtype=np.float64)
        return cls(q=qa, T=T, has_orientation=False, ids=None if ids is None else tuple(ids),
                   lines=None if lines is None else tuple(lines), source=source, sha256=sha256,
                   markers=M)  # fmt: skip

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
            markers=None if self.markers is None else self.markers[idx],
            bodies=None if self.bodies is None else self.bodies[idx],
        )  # fmt: skip

    @classmethod
    def simulate(cls, robot: Robot, q: ArrayLike, *, ids: Sequence[str] | None = None) -> Dataset:
        """Exact (noise-free) measurements of ``robot`` at joint values ``q``."""
        qa = robot.check_joints(q)
        return cls(q=qa, T=forward_kinematics(robot, qa), ids=None if ids is None else tuple(ids))


# ----------------------------------------------------------------------------------------
# CSV
_UNIT_SCALE = {"rad": 1.0, "deg": math.pi / 180.0, "m": 1.0, "mm": 1e-3}
_JOINT_UNITS = {"revolute": ("rad", "deg"), "prismatic": ("m", "mm")}
_QUAT = ("qw", "qx", "qy", "qz")
_REF = "ref_"
_REF_QUAT = tuple(_REF + c for c in _QUAT)
_RPY = ("roll", "pitch", "yaw")
_STEMS = re.compile(r"^(q\d+|x|y|z|roll|pitch|yaw)(?:_(.*))?$")
_POSE_STEMS = re.compile(r"^(x|y|z|roll|pitch|yaw)(?:_(.*))?$")
#: joint names that are column stems of their own; such a joint is read by position only
_RESERVED = re.compile(
    r"^(q\d+|x|y|z|roll|pitch|yaw|id|qw|qx|qy|qz|ref_.*|m\d+_[xyz]|b\d+_(x|y|z|roll|pitch|yaw|q[wxyz]))$"
)
#: a marker column ``m<k>_<x|y|z>_<unit>`` (docs/conventions.md, "Several markers per row")
_MARKER = re.compile(r"^m(\d+)_(x|y|z)(?:_(.*))?$")
#: at most this many markers per row
MAX_MARKERS = 64
#: a body column ``b<k>_<x|y|z|roll|pitch|yaw>_<unit>`` or ``b<k>_<qw|qx|qy|qz>``
#: (docs/conventions.md, "Several bodies per row"); body 1 is the ordinary pose columns
_BODY = re.compile(r"^b(\d+)_((?:x|y|z|roll|pitch|yaw)(?:_.*)?|qw|qx|qy|qz)$")
#: at most this many bodies per row
MAX_BODIES = 16

#: Tolerance of the joint-limit check (README, "Dataset CSV"): a value beyond a limit by at most
#: ``max(LIMIT_TOLERANCE_FRACTION * (upper - lower), LIMIT_TOLERANCE_RAD)`` (revolute) or
#: ``... LIMIT_TOLERANCE_M`` (prismatic) is read as given with a :class:`DatasetWarning` naming
#: the rows and the margin; beyond that it is an error.
LIMIT_TOLERANCE_FRACTION = 0.01
#: [rad]
LIMIT_TOLERANCE_RAD = 0.01
#: [m]
LIMIT_TOLERANCE_M = 1e-3


def joint_limit_tolerance(robot: Robot) -> Array:
    """How far, per joint, a dataset value may lie beyond the joint limits [rad or m], shape (n,).

    The larger of :data:`LIMIT_TOLERANCE_FRACTION` of the joint's range and
    :data:`LIMIT_TOLERANCE_RAD` (revolute) or :data:`LIMIT_TOLERANCE_M` (prismatic).
    """
    span = robot.limits[:, 1] - robot.limits[:, 0]
    floor = np.where(robot.revolute, LIMIT_TOLERANCE_RAD, LIMIT_TOLERANCE_M)
    tol: Array = np.maximum(LIMIT_TOLERANCE_FRACTION * span, floor)
    return tol


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def other_separator(header: Sequence[str], line: int) -> str | None:
    """The problem of a header read as one cell because the file is separated by ``;`` (a
    European spreadsheet's export, often with decimal commas), a tab or ``|``; else None."""
    separator = next((c for c in ";\t|" if len(header) == 1 and c in header[0]), None)
    if separator is None:
        return None
    shown = header[0] if len(header[0]) <= 40 else header[0][:37] + "..."
    return (
        f"line {line}: the header is one column, {shown!r}: the file is separated by "
        f"{separator!r}; kincal reads comma-separated values, with decimal points"
    )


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


def _is_comment(line: str) -> bool:
    """A comment line: its first non-blank character is ``#``."""
    return line.lstrip(" \t").startswith("#")


def csv_comments(text: str) -> tuple[str, ...]:
    """The comment lines before the header of a dataset CSV's text, without their ``#`` and
    the one space after it (``# robot: ARIA; ...`` gives ``robot: ARIA; ...``)."""
    out = []
    for raw in _physical_lines(text.removeprefix("\ufeff")):
        if _is_comment(raw):
            body = raw.lstrip(" \t")[1:]
            out.append(body[1:] if body.startswith(" ") else body)
        elif raw.strip(" \t,"):
            break  # the header
    return tuple(out)


def robot_comment(name: str, sha256: str, source: str) -> str:
    """The robot line of a dataset CSV: ``robot: NAME; model sha256 HEX; source: SPEC``.

    ``sha256`` is that of the model as used (``kincal.io.model_file.model_sha256``), ``source``
    the ``--robot`` value (a built-in name or the model file as given).
    """
    return f"robot: {name}; model sha256 {sha256}; source: {source}"


_ROBOT_LINE = re.compile(r"^robot: (.*); model sha256 [0-9a-f]{64}; source: ")


def _recorded_robot(comments: Sequence[str]) -> str | None:
    """The robot name of a dataset CSV's robot line (:func:`robot_comment`), or None."""
    for c in comments:
        m = _ROBOT_LINE.match(c)
        if m:
            return m.group(1)
    return None


def _rows(text: str, file: str) -> list[tuple[int, list[str]]]:
    """Every line with its 1-based number and its cells; bad lines refused with line and column."""
    problems: list[str] = []
    rows = []
    header: list[str] | None = None

    def where(line: int, index: int, names: list[str] | None) -> str:
        name = names[index].strip() if names is not None and index < len(names) else ""
        return f"line {line}, column {name!r}" if name else f"line {line}, cell {index + 1}"

    for number, raw in enumerate(_physical_lines(text), start=1):
        if header is None and _is_comment(raw):
            continue  # a comment line before the header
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
    recorded = _recorded_robot(csv_comments(text))
    if recorded is not None and recorded != robot.name:
        warnings.warn(
            f"{p}: the data were recorded for the robot {recorded!r} (its robot line), and are "
            f"read with the model {robot.name!r}: check --robot (joint values belong to the arm "
            "they were recorded on)",
            DatasetWarning,
            stacklevel=2,
        )
    ds = _parse(text, robot, file=str(p), sha256=_sha256(raw))
    for note in _repeated_rows(ds):
        warnings.warn(f"{p}: {note}", DatasetWarning, stacklevel=2)
    return ds


def _fail(file: str, problems: list[str], summary: str | None = None) -> InputError:
    shown = problems[:_MAX_LISTED]
    more = len(problems) - len(shown)
    body = "\n  ".join(shown) + (f"\n  ... and {more} more" if more > 0 else "")
    head = summary or f"{len(problems)} problem(s) in the dataset"
    return InputError(f"{head}:\n  {body}", file=file, problems=problems)


def _listing(items: Sequence[str]) -> str:
    """Column names for a message: ``a, b, c``."""
    return ", ".join(items)


def _joint_name_match(h: str, by_name: Mapping[str, int]) -> tuple[int, str | None] | None:
    """``(joint, unit)`` when column ``h`` is ``<joint name>`` or ``<joint name>_<unit>``."""
    if h in by_name:
        return by_name[h], None
    stem, sep, unit = h.rpartition("_")
    if sep and stem in by_name:
        return by_name[stem], unit
    return None


@dataclass
class _Header:
    """What the header says: each column's role and unit scale."""

    joints: dict[int, tuple[str, float]]  # 1-based joint -> (column, scale)
    form: str  # "position" (q1..qn) or "name" (joint names)
    pos: dict[str, dict[str, tuple[str, float]]]  # prefix ("" or "ref_") -> x/y/z -> ...
    rpy: dict[str, dict[str, tuple[str, float]]]
    quat: dict[str, list[str]]  # prefix -> the quaternion columns present
    ignored: list[str]
    markers: dict[int, dict[str, tuple[str, float]]]  # 1-based marker -> x/y/z -> (column, scale)
    bodies: list[int]  # the body numbers 2..K of b<k>_ columns (empty without)

    @property
    def has_reference(self) -> bool:
        return bool(self.pos[_REF] or self.rpy[_REF] or self.quat[_REF])

    @property
    def body_prefixes(self) -> list[str]:
        """``""`` (body 1, the pose columns) and ``b2_ .. bK_``; empty without body columns."""
        return ["", *(f"b{k}_" for k in self.bodies)] if self.bodies else []


def _header(names: list[str], robot: Robot, line: int, problems: list[str]) -> _Header:
    """Classify the header's columns; every problem goes to ``problems`` (with ``line``)."""
    L = f"line {line}"
    n = robot.n_joints
    joint_names = robot.joint_names or ()
    by_name = {nm: i + 1 for i, nm in enumerate(joint_names) if not _RESERVED.match(nm)}
    joints: dict[int, tuple[str, float]] = {}
    forms: dict[str, list[str]] = {"position": [], "name": []}
    beyond: list[str] = []
    pos: dict[str, dict[str, tuple[str, float]]] = {"": {}, _REF: {}}
    rpy: dict[str, dict[str, tuple[str, float]]] = {"": {}, _REF: {}}
    ignored: list[str] = []
    markers: dict[int, dict[str, tuple[str, float]]] = {}
    body_numbers: set[int] = set()

    def joint_column(h: str, j: int, unit: str | None, label: str, form: str) -> None:
        jt = robot.joint_types[j - 1]
        allowed = _JOINT_UNITS[jt]
        who = f"joint {j}" if form == "position" else f"joint {j} {label!r}"
        spellings = f"{label}_{allowed[0]}, {label}_{allowed[1]}"
        if unit is None:
            problems.append(
                f"{L}: column {h!r} has no unit; write one of {spellings} ({who} is {jt})"
            )
        elif unit not in _UNIT_SCALE:
            problems.append(
                f"{L}: column {h!r}: unknown unit {unit!r}; write one of {spellings} ({who} is {jt})"
            )
        elif unit not in allowed:
            problems.append(
                f"{L}: column {h!r}: {who} is {jt}, expected unit {' or '.join(allowed)}"
            )
        else:
            forms[form].append(h)
            if j in joints:
                problems.append(f"{L}: joint {j} is given twice ({joints[j][0]!r}, {h!r})")
            else:
                joints[j] = (h, _UNIT_SCALE[unit])

    for h in names:
        if h in _QUAT or h in _REF_QUAT or h in ("id", "") or h in PROVENANCE_COLUMNS:
            continue
        bm = _BODY.match(h)
        if bm:
            k = int(bm.group(1))
            if bm.group(1) != str(k) or k == 1 or not 2 <= k <= MAX_BODIES:
                why = ("body 1 is the ordinary pose columns (x_m .., roll_rad .. or qw ..)"
                       if k == 1 else f"extra bodies are numbered b2 .. b{MAX_BODIES}")  # fmt: skip
                problems.append(f"{L}: body column {h!r}: {why}")
                continue
            body_numbers.add(k)
            if bm.group(2) in _QUAT:
                continue  # read with the quaternion columns below
        named = _joint_name_match(h, by_name)
        if named is not None:
            joint_column(h, named[0], named[1], joint_names[named[0] - 1], "name")
            continue
        mk = _MARKER.match(h)
        if mk:
            k, s, unit = int(mk.group(1)), mk.group(2), mk.group(3)
            spell = f"m{k}_{s}_m or m{k}_{s}_mm"
            if unit is None or unit not in ("m", "mm"):
                what = "has no unit" if unit is None else f"unknown unit {unit!r}"
                problems.append(f"{L}: marker column {h!r} {what}; write {spell}")
            elif not 1 <= k <= MAX_MARKERS:
                problems.append(f"{L}: marker column {h!r}: markers are numbered 1..{MAX_MARKERS}")
            elif s in markers.setdefault(k, {}):
                problems.append(f"{L}: marker {k} {s} is given twice "
                                f"({markers[k][s][0]!r}, {h!r})")  # fmt: skip
            else:
                markers[k][s] = (h, _UNIT_SCALE[unit])
            continue
        prefix = _REF if h.startswith(_REF) and _POSE_STEMS.match(h[len(_REF) :]) else ""
        if bm:
            prefix = f"b{bm.group(1)}_"
        m = (_POSE_STEMS if prefix else _STEMS).match(h[len(prefix) :])
        if not m:
            if h.startswith("q") and h[1:2].isdigit():
                problems.append(f"{L}: column {h!r}: expected qI_rad/qI_deg")
            else:
                ignored.append(h)
            continue
        stem, unit = m.group(1), m.group(2)
        if stem.startswith("q"):
            j = int(stem[1:])
            if 1 <= j <= n:
                joint_column(h, j, unit, stem, "position")
            elif unit is None:
                problems.append(
                    f"{L}: column {h!r} has no unit; write {stem}_rad, {stem}_deg, {stem}_m or "
                    f"{stem}_mm as fits"
                )
            elif j < 1 or unit not in _UNIT_SCALE:
                problems.append(f"{L}: column {h!r}: unknown unit {unit!r}")
            else:
                beyond.append(h)
            continue
        name = prefix + stem
        units = ("m", "mm") if stem in ("x", "y", "z") else ("rad", "deg")
        if unit is None:
            problems.append(f"{L}: column {h!r} has no unit; write one of {name}_{units[0]}, "
                            f"{name}_{units[1]}")  # fmt: skip
            continue
        if unit not in units:
            problems.append(f"{L}: column {h!r}: expected unit {units[0]} or {units[1]}")
            continue
        target = (pos if stem in ("x", "y", "z") else rpy).setdefault(prefix, {})
        if stem in target:
            what = "position" if stem in ("x", "y", "z") else "angle"
            problems.append(f"{L}: {what} {name} is given twice")
            continue
        target[stem] = (h, _UNIT_SCALE[unit])

    # joints: one form, every joint exactly once
    form = "name" if forms["name"] and not forms["position"] else "position"
    if forms["position"] and forms["name"]:
        problems.append(
            f"{L}: joint columns are given both by position ({_listing(forms['position'])}) and "
            f"by joint name ({_listing(forms['name'])}); use one form for every joint"
        )
    elif joints or beyond or forms[form]:
        missing = [j for j in range(1, n + 1) if j not in joints]
        if missing or beyond:
            msg = f"{L}: the model {robot.name!r} has {n} joints"
            if missing:
                msg += f"; missing joint column(s) {_listing([_joint_hint(robot, j, form) for j in missing])}"
            if beyond:
                msg += f"; joint column(s) beyond the model: {', '.join(beyond)}"
            problems.append(msg)
    else:
        by_position = [_joint_hint(robot, j, "position") for j in range(1, n + 1)]
        by_joint_name = [_joint_hint(robot, j, "name") for j in range(1, n + 1)]
        problems.append(
            f"{L}: no joint columns (by position {_listing(by_position)}, or by joint name "
            f"{_listing(by_joint_name)}; _deg for degrees, _mm for millimetres)"
        )
    # the measured pose and the reference body's pose
    bodies = sorted(body_numbers)
    prefixes = ["", _REF, *(f"b{k}_" for k in bodies)]
    for p in prefixes:
        pos.setdefault(p, {})
        rpy.setdefault(p, {})
    quat = {p: [c for c in (p + q for q in _QUAT) if c in names] for p in prefixes}
    if bodies:
        gaps = [k for k in range(2, bodies[-1] + 1) if k not in body_numbers]
        if gaps:
            problems.append(f"{L}: bodies are numbered 2..K without gaps; missing body "
                            + ", ".join(f"b{k}_x_m .." for k in gaps))  # fmt: skip
        if markers:
            problems.append(
                f"{L}: marker columns (m1_x_m ..) and body columns (b2_x_m ..) cannot be mixed: "
                "give several points (markers) or several full poses (bodies) per row"
            )
        elif not (rpy[""] or quat[""]):
            problems.append(
                f"{L}: with body columns (b2_x_m ..) body 1 is a full pose: add its orientation "
                "roll_rad, pitch_rad, yaw_rad (or _deg) or qw, qx, qy, qz"
            )
    if markers:
        numbers = sorted(markers)
        gaps = [k for k in range(1, numbers[-1] + 1) if k not in markers]
        if gaps:
            problems.append(f"{L}: markers are numbered 1..K without gaps; missing marker(s) "
                            + ", ".join(f"m{k}_x_m, m{k}_y_m, m{k}_z_m" for k in gaps))  # fmt: skip
        for k in numbers:
            lack = [f"m{k}_{s}_m" for s in "xyz" if s not in markers[k]]
            if lack:
                problems.append(f"{L}: missing marker column(s) {_listing(lack)} (or _mm)")
        given = [c for c, _ in pos[""].values()] + [c for c, _ in rpy[""].values()] + quat[""]
        if given:
            problems.append(
                f"{L}: marker columns (m1_x_m ..) replace the measured pose; remove "
                f"{_listing(given)} (marker 1 is the tool point, marker data are position-only)"
            )
    for p in prefixes:
        if p == "" and markers:
            continue
        if p == _REF and not (pos[p] or rpy[p] or quat[p]):
            continue
        for s in ("x", "y", "z"):
            if s not in pos[p]:
                kind = ("position" if p == "" else "reference body position" if p == _REF
                        else f"body {p[1:-1]} position")  # fmt: skip
                problems.append(f"{L}: missing {kind} column {p}{s}_m (or {p}{s}_mm)")
        if rpy[p] and quat[p]:
            problems.append(f"{L}: give either {p}roll/pitch/yaw or {p}qw/qx/qy/qz, not both")
        if rpy[p] and len(rpy[p]) != 3:
            problems.append(
                f"{L}: missing orientation column(s) "
                + ", ".join(f"{p}{s}_rad" for s in _RPY if s not in rpy[p])
            )
        if quat[p] and len(quat[p]) != 4:
            missing_q = ", ".join(p + c for c in _QUAT if p + c not in names)
            problems.append(f"{L}: missing quaternion column(s) {missing_q}")
        if p == _REF and not (rpy[p] or quat[p]):
            problems.append(
                f"{L}: the reference body needs its orientation: ref_roll_rad, ref_pitch_rad, "
                "ref_yaw_rad (or _deg) or ref_qw, ref_qx, ref_qy, ref_qz"
            )
        if p not in ("", _REF) and not (rpy[p] or quat[p]):
            problems.append(
                f"{L}: body {p[1:-1]} needs its orientation: {p}roll_rad, {p}pitch_rad, "
                f"{p}yaw_rad (or _deg) or {p}qw, {p}qx, {p}qy, {p}qz (a point is a marker column)"
            )
    return _Header(joints=joints, form=form, pos=pos, rpy=rpy, quat=quat, ignored=ignored,
                   markers=markers, bodies=bodies)  # fmt: skip


def _joint_hint(robot: Robot, j: int, form: str) -> str:
    """The column name that joint ``j`` (1-based) would have, in SI units (``q1_m``, ``arm_1_joint_rad``)."""
    unit = _JOINT_UNITS[robot.joint_types[j - 1]][0]
    name = (robot.joint_names or ())[j - 1] if form == "name" else f"q{j}"
    if _RESERVED.match(name):
        name = f"q{j}"
    return f"{name}_{unit}"


def _rotations(
    vals: Array, rpy: Mapping[str, tuple[str, float]], quat: Sequence[str], prefix: str,
    lines: Sequence[int], problems: list[str],
) -> Array | None:  # fmt: skip
    """Rotation matrices (N, 3, 3) from the orientation columns' values, or None without any."""
    if rpy:
        for i, s in enumerate(_RPY):
            name, unit = rpy[s]
            turn = 2.0 * math.pi / unit  # a full turn in the column's unit
            for r in np.nonzero(np.abs(vals[:, i]) > turn * (1.0 + 1e-9))[0][:_MAX_LISTED].tolist():
                hint = ""
                if name.endswith("_rad"):
                    hint = (
                        f" (degrees given as radians? name the column {name[: -len('_rad')]}_deg)"
                    )
                problems.append(
                    f"line {lines[r]}, column {name!r}: {vals[r, i]:.6g} "
                    f"{name.rsplit('_', 1)[-1]} is more than a full turn{hint}"
                )
        return matrix_from_rpy_zyx(vals * np.array([rpy[s][1] for s in _RPY]))
    if not quat:
        return None
    norm = np.linalg.norm(vals, axis=1)
    for rq in np.nonzero(np.abs(norm - 1.0) > 1e-3)[0].tolist():
        problems.append(
            f"line {lines[rq]}, columns {prefix}qw..{prefix}qz: quaternion norm {norm[rq]:.6g} "
            "is not 1 (tolerance 1e-3)"
        )
    return matrix_from_quat_wxyz(np.where(norm[:, None] > 0, vals, [1.0, 0, 0, 0]))


def _parse(text: str, robot: Robot, *, file: str, sha256: str | None) -> Dataset:
    # drop fully empty lines, keep line numbers
    numbered = [(i, r) for i, r in _rows(text, file) if any(c.strip() for c in r)]
    if not numbered:
        raise InputError("empty file: a header line is required", file=file)
    header_line, header = numbered[0]
    names = [h.strip() for h in header]
    separated = other_separator(names, header_line)
    if separated is not None:
        raise _fail(file, [separated], "bad header")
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
    hd = _header(names, robot, header_line, problems)
    if problems:
        raise _fail(file, problems, "bad header")
    if hd.ignored:
        warnings.warn(
            f"{file}: ignoring column(s) {', '.join(repr(c) for c in hd.ignored)}",
            DatasetWarning,
            stacklevel=3,
        )
    # the numeric columns, in blocks
    numeric: list[str] = []
    block: dict[str, slice] = {}

    def add(key: str, columns: Sequence[str]) -> None:
        block[key] = slice(len(numeric), len(numeric) + len(columns))
        numeric.extend(columns)

    add("q", [hd.joints[j][0] for j in range(1, n + 1)])
    body_cols = [_pose_columns(hd, p) for p in hd.body_prefixes]  # read with their gaps
    for p in ("", _REF):
        if p == "" and hd.bodies:
            continue
        add(p + "xyz", [hd.pos[p][s][0] for s in "xyz" if s in hd.pos[p]])
        add(p + "rpy", [hd.rpy[p][s][0] for s in _RPY if s in hd.rpy[p]])
        add(p + "quat", [] if hd.rpy[p] else hd.quat[p])
    data_rows = numbered[1:]
    if not data_rows:
        raise InputError("no data rows after the header", file=file)
    col_index = {h: i for i, h in enumerate(names)}
    vals = np.full((len(data_rows), len(numeric)), np.nan)
    K = len(hd.markers)
    mvals = np.full((len(data_rows), K, 3), np.nan)
    bvals = np.full((len(data_rows), len(body_cols), 7), np.nan)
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
        for k in range(K):
            cols = [hd.markers[k + 1][s][0] for s in "xyz"]
            texts = [row[col_index[h]] for h in cols]
            if all(t.strip() == "" for t in texts):
                continue  # occluded: all three cells empty
            for i, (h, t) in enumerate(zip(cols, texts, strict=True)):
                mvals[r, k, i] = number_cell(t, line, h, problems) * hd.markers[k + 1]["xyz"[i]][1]
        if (
            K
            and not np.isfinite(mvals[r]).all(axis=1).any()
            and not any(p.startswith(f"line {line},") for p in problems)
        ):
            problems.append(f"line {line}: every marker is occluded (all marker cells empty)")
        for k, bc in enumerate(body_cols):
            texts = [row[col_index[h]] for h in bc]
            if all(t.strip() == "" for t in texts):
                continue  # missing in this row: all its cells empty
            for i, (h, t) in enumerate(zip(bc, texts, strict=True)):
                bvals[r, k, i] = number_cell(t, line, h, problems)
        if (
            body_cols
            and np.isnan(bvals[r, :, 0]).all()
            and not any(p.startswith(f"line {line},") for p in problems)
        ):
            problems.append(f"line {line}: every body is missing (all pose cells empty)")
        ids.append(row[col_index["id"]].strip() if "id" in col_index else str(r))
    if problems:
        raise _fail(file, problems)
    if K:
        return _marker_dataset(robot, hd, vals, block, mvals, ids, lines, file, sha256)
    if body_cols:
        return _body_dataset(robot, hd, vals, block, bvals, ids, lines, file, sha256)
    q = vals[:, block["q"]] * np.array([hd.joints[j][1] for j in range(1, n + 1)])
    xyz = vals[:, block["xyz"]] * np.array([hd.pos[""][s][1] for s in "xyz"])
    R = _rotations(vals[:, block["rpy"]] if hd.rpy[""] else vals[:, block["quat"]],
                   hd.rpy[""], hd.quat[""], "", lines, problems)  # fmt: skip
    has_orientation = R is not None
    T = transform_from_rotation_translation(np.eye(3) if R is None else R, xyz)
    if hd.has_reference:
        # the measurement in the reference body's frame: T_ref^-1 @ T_meas
        xyz_ref = vals[:, block[_REF + "xyz"]] * np.array([hd.pos[_REF][s][1] for s in "xyz"])
        R_ref = _rotations(
            vals[:, block[_REF + "rpy"]] if hd.rpy[_REF] else vals[:, block[_REF + "quat"]],
            hd.rpy[_REF], hd.quat[_REF], _REF, lines, problems,
        )  # fmt: skip
        assert R_ref is not None  # the header check requires the reference orientation
        T = invert_transform(transform_from_rotation_translation(R_ref, xyz_ref)) @ T
        if not has_orientation:
            T[:, :3, :3] = np.eye(3)
        xyz = T[:, :3, 3]
    notes = _check_limits(robot, q, hd, lines, problems)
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
    for note in notes:
        warnings.warn(f"{file}: {note}", DatasetWarning, stacklevel=3)
    return Dataset(q=q, T=T, has_orientation=has_orientation, ids=tuple(ids), lines=tuple(lines),
                   source=file, sha256=sha256)  # fmt: skip


def _marker_dataset(
    robot: Robot, hd: _Header, vals: Array, block: Mapping[str, slice], M: Array,
    ids: list[str], lines: list[int], file: str, sha256: str | None,
) -> Dataset:  # fmt: skip
    """The dataset of a file with marker columns: markers (in the reference body's frame)."""
    problems: list[str] = []
    n = robot.n_joints
    q = vals[:, block["q"]] * np.array([hd.joints[j][1] for j in range(1, n + 1)])
    if hd.has_reference:
        xyz_ref = vals[:, block[_REF + "xyz"]] * np.array([hd.pos[_REF][s][1] for s in "xyz"])
        R_ref = _rotations(
            vals[:, block[_REF + "rpy"]] if hd.rpy[_REF] else vals[:, block[_REF + "quat"]],
            hd.rpy[_REF], hd.quat[_REF], _REF, lines, problems,
        )  # fmt: skip
        if R_ref is not None:
            # m_ref = R_ref^T (m - p_ref), row by row (NaN stays NaN)
            M = np.einsum("nji,nkj->nki", R_ref, M - xyz_ref[:, None, :])
    notes = _check_limits(robot, q, hd, lines, problems)
    if not robot.identify_mask[5 * n : 5 * n + 3].any():
        reach = _reach(robot)
        dist = np.linalg.norm(M - robot.base[:3], axis=2)  # NaN where occluded
        far = np.nan_to_num(dist, nan=0.0) > 1.5 * reach + 0.1
        for r, k in zip(*np.nonzero(far), strict=True):
            if len(problems) > 2 * _MAX_LISTED:
                break
            problems.append(
                f"line {lines[r]}, columns m{k + 1}_x/y/z: position {dist[r, k]:.6g} m from the "
                f"base is beyond the arm's reach (~{reach:.3g} m)"
            )
    if problems:
        raise _fail(file, problems)
    for note in notes:
        warnings.warn(f"{file}: {note}", DatasetWarning, stacklevel=4)
    return Dataset.from_markers(q, M, ids=ids, lines=lines, source=file, sha256=sha256)


#: two rows whose joint values and measurements all agree to this [m, rad] are one measurement
#: (re-saved, converted to mm/deg, or copied into another file), not two
SAME_ROW_TOLERANCE = 1e-9


def _row_keys(ds: Dataset) -> list[bytes]:
    """Each row's joint values and measured values (poses, markers or bodies), quantised to
    :data:`SAME_ROW_TOLERANCE` (NaN for an occluded marker or a missing body kept as such)."""
    parts = [ds.q, ds.T[:, :3, :].reshape(len(ds), -1)]
    if ds.markers is not None:
        parts.append(ds.markers.reshape(len(ds), -1))
    if ds.bodies is not None:
        parts.append(ds.bodies[:, :, :3, :].reshape(len(ds), -1))
    cells = np.hstack(parts) / SAME_ROW_TOLERANCE
    quantised = np.where(np.isfinite(cells), np.round(cells), np.nan) + 0.0  # -0.0 -> 0.0
    return [row.tobytes() for row in np.ascontiguousarray(quantised)]


def shared_rows(reference: Dataset, other: Dataset) -> list[tuple[int, int]]:
    """The rows of ``other`` that are rows of ``reference``: ``(row in other, row in
    reference)`` pairs (0-based) of rows whose joint values and measurements agree to
    :data:`SAME_ROW_TOLERANCE`. A held-out set must share none with the calibration data: a
    revisit of a pose has a measurement of its own (its noise), a copied row does not."""
    return _matches(_row_keys(reference), _row_keys(other))


def _matches(reference: Sequence[bytes], other: Sequence[bytes]) -> list[tuple[int, int]]:
    """``(i, j)`` for each key ``other[i]`` found in ``reference``, ``j`` its first place there."""
    first: dict[bytes, int] = {}
    for r, key in enumerate(reference):
        first.setdefault(key, r)
    return [(r, first[key]) for r, key in enumerate(other) if key in first]


def _repeated_rows(ds: Dataset) -> list[str]:
    """A note when rows equal an earlier row in every value (joint values and measurements, to
    :data:`SAME_ROW_TOLERANCE`, the test of :func:`shared_rows`): most likely a row written
    twice, which counts one measurement twice and makes the standard errors too small (a
    repeated visit of a pose has readings of its own)."""
    lines = ds.lines or tuple(range(1, len(ds) + 1))
    keys = _row_keys(ds)
    repeats = [(lines[r], lines[first]) for r, first in _matches(keys, keys) if first != r]
    if not repeats:
        return []
    listed = ", ".join(f"line {a} = line {b}" for a, b in repeats[:_MAX_LISTED])
    more = f" and {len(repeats) - _MAX_LISTED} more" if len(repeats) > _MAX_LISTED else ""
    return [
        f"{len(repeats)} row(s) repeat an earlier row in every value ({listed}{more}): a row "
        "written twice counts one measurement twice and makes the standard errors too small; "
        "remove the copies (a repeated visit of a pose has readings of its own)"
    ]


def _pose_columns(hd: _Header, p: str) -> list[str]:
    """The pose columns of body prefix ``p``: x, y, z, then roll, pitch, yaw or qw .. qz."""
    xyz = [hd.pos[p][s][0] for s in "xyz"]
    return xyz + ([hd.rpy[p][s][0] for s in _RPY] if hd.rpy[p] else hd.quat[p])


def _reference(
    hd: _Header, vals: Array, block: Mapping[str, slice], lines: Sequence[int],
    problems: list[str],
) -> Array | None:  # fmt: skip
    """The reference body's poses ``T_world_ref`` (N, 4, 4), or None without ``ref_*``."""
    if not hd.has_reference:
        return None
    xyz_ref = vals[:, block[_REF + "xyz"]] * np.array([hd.pos[_REF][s][1] for s in "xyz"])
    R_ref = _rotations(
        vals[:, block[_REF + "rpy"]] if hd.rpy[_REF] else vals[:, block[_REF + "quat"]],
        hd.rpy[_REF], hd.quat[_REF], _REF, lines, problems,
    )  # fmt: skip
    return None if R_ref is None else transform_from_rotation_translation(R_ref, xyz_ref)


def _body_dataset(
    robot: Robot, hd: _Header, vals: Array, block: Mapping[str, slice], bvals: Array,
    ids: list[str], lines: list[int], file: str, sha256: str | None,
) -> Dataset:  # fmt: skip
    """The dataset of a file with body columns (b2_x_m ..): every body's pose (in the reference
    body's frame), NaN where a body is missing."""
    problems: list[str] = []
    n = robot.n_joints
    q = vals[:, block["q"]] * np.array([hd.joints[j][1] for j in range(1, n + 1)])
    N, K = bvals.shape[:2]
    B = np.full((N, K, 4, 4), np.nan)
    for k, p in enumerate(hd.body_prefixes):
        here = np.nonzero(np.isfinite(bvals[:, k, 0]))[0]
        if not here.size:
            continue
        xyz = bvals[here, k, :3] * np.array([hd.pos[p][s][1] for s in "xyz"])
        rot = bvals[here, k, 3:6] if hd.rpy[p] else bvals[here, k, 3:7]
        R = _rotations(rot, hd.rpy[p], hd.quat[p], p, [lines[i] for i in here], problems)
        assert R is not None  # the header check requires every body's orientation
        B[here, k] = transform_from_rotation_translation(R, xyz)
    T_ref = _reference(hd, vals, block, lines, problems)
    if T_ref is not None:
        B = invert_transform(T_ref)[:, None] @ B  # NaN stays NaN
    notes = _check_limits(robot, q, hd, lines, problems)
    if not robot.identify_mask[5 * n : 5 * n + 3].any():
        reach = _reach(robot)
        dist = np.linalg.norm(B[:, :, :3, 3] - robot.base[:3], axis=2)  # NaN where missing
        far = np.nan_to_num(dist, nan=0.0) > 1.5 * reach + 0.1
        for r, k in zip(*np.nonzero(far), strict=True):
            if len(problems) > 2 * _MAX_LISTED:
                break
            cols = "x/y/z" if k == 0 else f"b{k + 1}_x/y/z"
            problems.append(
                f"line {lines[r]}, columns {cols}: position {dist[r, k]:.6g} m from the "
                f"base is beyond the arm's reach (~{reach:.3g} m)"
            )
    if problems:
        raise _fail(file, problems)
    for note in notes:
        warnings.warn(f"{file}: {note}", DatasetWarning, stacklevel=4)
    return Dataset.from_bodies(q, B, ids=ids, lines=lines, source=file, sha256=sha256)


def _check_limits(
    robot: Robot, q: Array, hd: _Header, lines: Sequence[int], problems: list[str]
) -> list[str]:
    """Joint values beyond the limits: errors beyond :func:`joint_limit_tolerance` (appended to
    ``problems``); the warnings for values within it (returned)."""
    lo, hi = robot.limits[:, 0], robot.limits[:, 1]
    tol = joint_limit_tolerance(robot)
    notes: list[str] = []
    for j in range(robot.n_joints):
        h = hd.joints[j + 1][0]
        revolute = robot.joint_types[j] == "revolute"
        unit = "rad" if revolute else "m"
        margin = np.maximum(lo[j] - q[:, j], q[:, j] - hi[j])
        bad = np.nonzero(margin > tol[j])[0]
        if bad.size:
            hint = ""
            if h.endswith("_rad") and np.max(np.abs(q[:, j])) > 2 * math.pi + 1e-6:
                hint = f" (degrees given as radians? name the column {h[: -len('_rad')]}_deg)"
            for r in bad[:_MAX_LISTED]:
                problems.append(
                    f"line {lines[r]}, column {h!r}: {q[r, j]:.6g} {unit} is outside the joint "
                    f"limits [{lo[j]:.6g}, {hi[j]:.6g}]{hint}"
                )
        slight = np.nonzero((margin > 1e-9) & (margin <= tol[j]))[0]
        if slight.size:
            most = float(np.max(margin[slight]))
            small, factor = ("deg", 180.0 / math.pi) if revolute else ("mm", 1e3)
            shown = ", ".join(str(lines[r]) for r in slight[:20])
            if slight.size > 20:
                shown += f" and {slight.size - 20} more"
            notes.append(
                f"column {h!r}: {slight.size} value(s) beyond the joint limits "
                f"[{lo[j]:.6g}, {hi[j]:.6g}] {unit} by up to {most:.3g} {unit} "
                f"({most * factor:.3g} {small}), within the tolerance {tol[j]:.3g} {unit}; read "
                f"as given: line(s) {shown}"
            )
    return notes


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
    joint_columns: str = "q",
    reference: ArrayLike | None = None,
    extra: Mapping[str, ArrayLike] | None = None,
    comment: str | Sequence[str] | None = None,
) -> str:
    """CSV text of a dataset (full float precision).

    Parameters
    ----------
    dataset : Dataset
    robot : Robot, optional
        Gives the joint types (units ``_m`` / ``_mm`` for prismatic joints) and names; without
        it every joint is written as revolute.
    degrees, mm : bool
        Angles in degrees, lengths in millimetres (default radians and metres).
    orientation : {"rpy", "quat"}
        ``roll, pitch, yaw`` or ``qw, qx, qy, qz`` columns (also for the reference body).
    joint_columns : {"q", "names"}
        Joint columns by position (``q1_rad`` ..) or by the robot's joint names
        (``arm_1_joint_rad``, ``torso_lift_joint_m``); ``"names"`` needs ``robot``.
    reference : array_like, shape (N, 4, 4), optional
        Poses ``T_world_ref`` of a reference body, written as the ``ref_*`` columns; the rows
        of ``dataset.T`` are then measured poses in the same world frame, and :func:`read_csv`
        returns ``T_ref^-1 @ T`` [m]. A dataset with ``markers`` or ``bodies`` is in the
        reference body's frame (as :func:`read_csv` returns it) and written as ``T_ref @ m``,
        ``T_ref @ B``.
    extra : mapping of str to array_like, shape (N,), optional
        More columns, written after the others.
    comment : str or sequence of str, optional
        Comment lines written before the header, each as ``# <line>`` (e.g.
        :func:`robot_comment`); :func:`read_csv` skips them. A line may not contain a line
        break.
    """
    n = dataset.n_joints
    comments = [comment] if isinstance(comment, str) else list(comment or ())
    for c in comments:
        if not isinstance(c, str) or "\n" in c or "\r" in c:
            raise InputError(f"a comment line must be one line of text, received {c!r}",
                             key="comment")  # fmt: skip
    choice(orientation, "orientation", ("rpy", "quat"))
    choice(joint_columns, "joint_columns", ("q", "names"))
    if joint_columns == "names":
        if robot is None or robot.n_joints != n:
            raise InputError("joint columns by name need the robot (with the dataset's joint "
                             "count)", key="joint_columns")  # fmt: skip
        stems = list(robot.joint_names or ())
    else:
        stems = [f"q{j + 1}" for j in range(n)]
    revolute = np.ones(n, dtype=bool) if robot is None else robot.revolute
    ang_u = "deg" if degrees else "rad"
    len_u = "mm" if mm else "m"
    ang_s = 180.0 / math.pi if degrees else 1.0
    len_s = 1e3 if mm else 1.0
    header = ["id"]
    header += [f"{stems[j]}_{ang_u if revolute[j] else len_u}" for j in range(n)]
    cols = [dataset.q[:, j] * (ang_s if revolute[j] else len_s) for j in range(n)]

    def pose(prefix: str, T: Array, with_orientation: bool) -> None:
        header.extend(f"{prefix}{s}_{len_u}" for s in "xyz")
        cols.extend(T[:, j, 3] * len_s for j in range(3))
        if not with_orientation:
            return
        if orientation == "rpy":
            header.extend(f"{prefix}{s}_{ang_u}" for s in _RPY)
            rpy = rpy_zyx_from_matrix(T[:, :3, :3]) * ang_s
            cols.extend(rpy[:, j] for j in range(3))
        else:
            header.extend(prefix + c for c in _QUAT)
            qu = quat_wxyz_from_matrix(T[:, :3, :3])
            cols.extend(qu[:, j] for j in range(4))

    marker_cells: list[list[str]] = []  # marker cells, empty where occluded
    blanks: list[tuple[int, int, NDArray[np.bool_]]] = []  # body columns a..b empty in rows
    B = dataset.bodies
    if reference is not None:
        T_ref = float_array(reference, "reference", (len(dataset), 4, 4))
        if B is not None:
            B = T_ref[:, None] @ B  # the bodies are in the reference body's frame (NaN stays)

    def body(prefix: str, k: int) -> None:
        assert B is not None
        missing = ~np.all(np.isfinite(B[:, k]), axis=(1, 2))
        a = len(cols)
        pose(prefix, np.where(missing[:, None, None], np.eye(4), B[:, k]), True)
        blanks.append((a, len(cols), missing))

    if B is not None:
        body("", 0)
    elif dataset.markers is None:
        pose("", dataset.T, dataset.has_orientation)
    if reference is not None:
        pose(_REF, T_ref, True)
    for kb in range(1, dataset.n_bodies):
        body(f"b{kb + 1}_", kb)
    if dataset.markers is not None:
        M = dataset.markers
        if reference is not None:
            M = np.einsum("nij,nkj->nki", T_ref[:, :3, :3], M) + T_ref[:, None, :3, 3]
        for i in range(M.shape[1]):
            header.extend(f"m{i + 1}_{s}_{len_u}" for s in "xyz")
        marker_cells = [
            ["" if not np.isfinite(v) else repr(float(v * len_s)) for v in M[r].ravel()]
            for r in range(len(dataset))
        ]
    n_pose = len(cols)
    if extra:
        for k, v in extra.items():
            header.append(k)
            cols.append(np.asarray(v, dtype=np.float64))
    buf = io.StringIO()
    buf.writelines(f"# {c}\n" for c in comments)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    ids = dataset.ids if dataset.ids is not None else tuple(str(i) for i in range(len(dataset)))
    for row in range(len(dataset)):
        values = [repr(float(c[row])) for c in cols]
        for a, b, missing in blanks:
            if missing[row]:
                values[a:b] = [""] * (b - a)
        w.writerow(
            [
                ids[row],
                *values[:n_pose],
                *(marker_cells[row] if marker_cells else []),
                *values[n_pose:],
            ]
        )
    return buf.getvalue()


def write_csv(
    path: str | os.PathLike[str],
    dataset: Dataset,
    robot: Robot | None = None,
    *,
    degrees: bool = False,
    mm: bool = False,
    orientation: str = "rpy",
    joint_columns: str = "q",
    reference: ArrayLike | None = None,
    extra: Mapping[str, ArrayLike] | None = None,
    comment: str | Sequence[str] | None = None,
) -> None:
    """Write a dataset CSV atomically; the options are those of :func:`dataset_to_csv_text`."""
    text = dataset_to_csv_text(
        dataset, robot, degrees=degrees, mm=mm, orientation=orientation,
        joint_columns=joint_columns, reference=reference, extra=extra, comment=comment,
    )  # fmt: skip
    write_text(path, text)
