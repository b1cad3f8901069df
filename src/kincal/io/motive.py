"""OptiTrack Motive CSV exports (format 1.2x): read, write, and poses in the robot base.

The format, as read here (see ``docs/motive.md``)::

    Format Version,1.23,Take Name,...,Rotation Type,Quaternion,Length Units,Meters,...
    <empty line>
    ,Type,Rigid Body,Rigid Body,...,Rigid Body Marker,...,Marker,...
    ,Name,device02,device02,...,device02:Marker1,...,device02:Marker1,...
    ,ID,9E20...,9E20...,...
    ,Parent,...                                  (optional, newer Motive versions)
    ,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,Mean Marker Error,...
    Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,,...
    72210,722.1,0.134648,-0.97705,...

Quaternions are stored ``X, Y, Z, W`` (scalar last) and are returned scalar first
(``quat_wxyz``). Lengths are in the header's ``Length Units`` and are returned in metres.
Empty cells are occlusions and become NaN, never zero. The number of frames is counted from
the data rows (the header's frame counts describe the original take, not the export).

Motive's world frame is Y-up and right-handed. ``read_motive_csv(..., up_axis="y")`` turns it
into a Z-up frame as ROS ``mocap_optitrack`` does: positions ``(x, y, z) -> (x, -z, y)`` and
rotations conjugated by the same matrix :data:`R_ZUP_YUP`.

Poses of the base and the probe bodies give the end-effector pose in the robot base frame
(paper, sec. 5.1, Fig. 9) through :func:`probe_pose_in_base`.
"""

from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError
from kincal.io.plateaus import (
    JOINT_SPEED_MAX,
    MAX_GAP_S,
    MIN_DURATION_S,
    PROBE_SPEED_MAX,
    WINDOW_S,
    PlateauPoses,
    Plateaus,
    average_poses,
    find_plateaus,
    mean_pose,
)
from kincal.registration import _register_batch

if TYPE_CHECKING:
    from kincal.dataset import Dataset

__all__ = [
    "LENGTH_UNITS",
    "PROBE_LEVER_M",
    "R_ZUP_YUP",
    "MarkerPoseFit",
    "MotiveImport",
    "MotiveRigidBody",
    "MotiveTake",
    "import_motive",
    "pose_from_markers",
    "probe_pose_in_base",
    "read_motive_csv",
    "write_motive_csv",
]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]

#: Metres per unit of Motive's ``Length Units`` header values (matched case-insensitively).
LENGTH_UNITS: Mapping[str, float] = MappingProxyType(
    {"Meters": 1.0, "Centimeters": 0.01, "Millimeters": 0.001}
)

#: Rotation from Motive's Y-up world to a Z-up world: ``p_zup = R_ZUP_YUP @ p_yup``, i.e.
#: ``(x, y, z) -> (x, -z, y)``, a rotation of +90 deg about x (as ROS ``mocap_optitrack``).
R_ZUP_YUP: Array = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
R_ZUP_YUP.flags.writeable = False

_TIME_LABEL = "Time (Seconds)"
_RIGID_BODY = "Rigid Body"
_RIGID_BODY_MARKER = "Rigid Body Marker"
_MARKER = "Marker"
_MARKER_ERROR_COMPONENTS = ("Mean Marker Error", "Error Per Marker")


def _frozen(a: ArrayLike, dtype: type = np.float64) -> NDArray[Any]:
    arr: NDArray[Any] = np.array(a, dtype=dtype)  # a private copy
    arr.flags.writeable = False
    return arr


def _frozen_markers(
    markers: Mapping[str, ArrayLike] | None, n: int, what: str
) -> Mapping[str, Array]:
    out: dict[str, Array] = {}
    for name, pos in (markers or {}).items():
        arr = _frozen(pos)
        if arr.shape != (n, 3):
            raise InputError(
                f"expected shape ({n}, 3), received {arr.shape}", key=f"{what}[{name!r}]"
            )
        out[str(name)] = arr
    return MappingProxyType(out)


@dataclass(frozen=True, eq=False, kw_only=True)
class MotiveRigidBody:
    """One rigid body of a Motive take; arrays are read-only, NaN where occluded.

    Attributes
    ----------
    name : str
        Asset name in Motive, e.g. ``"device02"``.
    positions : ndarray, shape (F, 3)
        Position of the rigid-body frame (its pivot) in the take's world frame [m].
    quat_wxyz : ndarray, shape (F, 4)
        Orientation of the rigid body in the world frame, scalar first, as exported (unit to
        the file's rounding).
    id : str
        Motive's asset ID (a hex string in format 1.23), ``""`` if not exported.
    mean_marker_error : ndarray, shape (F,)
        Mean distance between the measured and the expected markers [m]; NaN if absent.
    markers : mapping of str to ndarray, shape (F, 3)
        Measured (reconstructed) positions of the markers labelled to this body [m], keyed by
        marker name without the ``"<body>:"`` prefix.
    solved_markers : mapping of str to ndarray, shape (F, 3)
        Motive's ``Rigid Body Marker`` columns: where the markers should be according to the
        solved pose [m], keyed like ``markers``.
    """

    name: str
    positions: Array
    quat_wxyz: Array
    id: str = ""
    mean_marker_error: Array | None = None
    markers: Mapping[str, Array] | None = None
    solved_markers: Mapping[str, Array] | None = None

    def __post_init__(self) -> None:
        pos = _frozen(self.positions)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise InputError(f"expected shape (F, 3), received {pos.shape}", key="positions")
        n = pos.shape[0]
        quat = _frozen(self.quat_wxyz)
        if quat.shape != (n, 4):
            raise InputError(f"expected shape ({n}, 4), received {quat.shape}", key="quat_wxyz")
        if self.mean_marker_error is None:
            err = _frozen(np.full(n, np.nan))
        else:
            err = _frozen(self.mean_marker_error)
            if err.shape != (n,):
                raise InputError(
                    f"expected shape ({n},), received {err.shape}", key="mean_marker_error"
                )
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "quat_wxyz", quat)
        object.__setattr__(self, "mean_marker_error", err)
        object.__setattr__(self, "markers", _frozen_markers(self.markers, n, "markers"))
        object.__setattr__(
            self, "solved_markers", _frozen_markers(self.solved_markers, n, "solved_markers")
        )

    @property
    def n_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.positions.shape[0])

    def transforms(self) -> Array:
        """Poses ``T_world_body`` of the rigid body.

        Returns
        -------
        ndarray, shape (F, 4, 4)
            Homogeneous transforms [m]; the quaternion is normalised first. Frames where the
            body is occluded are NaN (except the last row ``[0, 0, 0, 1]``).
        """
        T = np.zeros((self.n_frames, 4, 4))
        T[:, :3, :3] = _matrix_from_quat_wxyz(self.quat_wxyz)
        T[:, :3, 3] = self.positions
        T[:, 3, 3] = 1.0
        return T


@dataclass(frozen=True, eq=False, kw_only=True)
class MotiveTake:
    """A Motive take: frame numbers, times and tracked assets, SI units, read-only arrays.

    Attributes
    ----------
    time : ndarray, shape (F,)
        Time since the start of the take [s], strictly increasing.
    rigid_bodies : tuple of MotiveRigidBody
        In the order of the file.
    frames : ndarray of int64, shape (F,)
        Motive frame numbers; default ``0 .. F-1``.
    frame_rate : float
        Export frame rate [Hz]; default (``None``) estimated from ``time``.
    markers : mapping of str to ndarray, shape (F, 3)
        Markers not labelled to a rigid body (full Motive names) [m].
    metadata : mapping of str to str
        The key/value pairs of the first header line, verbatim.
    R_world_motive : ndarray, shape (3, 3)
        Axis change applied on reading: ``p_world = R_world_motive @ p_motive``. Identity
        when the data are in Motive's own frame; :data:`R_ZUP_YUP` after ``up_axis="y"``.
    source : str
        The file the take was read from, ``""`` if built in memory.
    """

    time: Array
    rigid_bodies: tuple[MotiveRigidBody, ...]
    frames: NDArray[np.int64] | None = None
    frame_rate: float | None = None
    markers: Mapping[str, Array] | None = None
    metadata: Mapping[str, str] | None = None
    R_world_motive: Array | None = None
    source: str = ""

    def __post_init__(self) -> None:
        time = _frozen(self.time)
        if time.ndim != 1:
            raise InputError(f"expected shape (F,), received {time.shape}", key="time")
        n = time.shape[0]
        if not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0):
            raise InputError("must be finite and strictly increasing", key="time")
        if self.frames is None:
            frames = _frozen(np.arange(n), np.int64)
        else:
            frames = _frozen(self.frames, np.int64)
            if frames.shape != (n,):
                raise InputError(f"expected shape ({n},), received {frames.shape}", key="frames")
        bodies = tuple(self.rigid_bodies)
        for body in bodies:
            if not isinstance(body, MotiveRigidBody):
                raise InputError("must hold MotiveRigidBody objects", key="rigid_bodies")
        names = [b.name for b in bodies]
        for body in bodies:
            if body.n_frames != n:
                raise InputError(
                    f"has {body.n_frames} frames, the take has {n}",
                    key=f"rigid_bodies[{body.name!r}]",
                )
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise InputError(f"duplicate rigid-body names {dup}", key="rigid_bodies")
        if self.frame_rate is None:
            rate = float(1.0 / np.median(np.diff(time))) if n > 1 else math.nan
        else:
            rate = float(self.frame_rate)
            if not rate > 0 or not math.isfinite(rate):
                raise InputError(f"must be positive and finite, received {rate}", key="frame_rate")
        R = np.eye(3) if self.R_world_motive is None else _signed_permutation(self.R_world_motive)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "frames", frames)
        object.__setattr__(self, "rigid_bodies", bodies)
        object.__setattr__(self, "frame_rate", rate)
        object.__setattr__(self, "markers", _frozen_markers(self.markers, n, "markers"))
        object.__setattr__(
            self,
            "metadata",
            MappingProxyType({str(k): str(v) for k, v in (self.metadata or {}).items()}),
        )
        object.__setattr__(self, "R_world_motive", _frozen(R))

    @property
    def n_frames(self) -> int:
        """Number of frames ``F`` (counted from the data rows)."""
        return int(self.time.shape[0])

    @property
    def rigid_body_names(self) -> tuple[str, ...]:
        """Names of the rigid bodies, in file order."""
        return tuple(b.name for b in self.rigid_bodies)

    def rigid_body(self, name: str) -> MotiveRigidBody:
        """The rigid body called ``name``.

        Raises
        ------
        InputError
            If there is none; the message lists the available names.
        """
        for body in self.rigid_bodies:
            if body.name == name:
                return body
        where = f" in {self.source}" if self.source else ""
        raise InputError(
            f"no rigid body {name!r}{where}; available: {list(self.rigid_body_names)}",
            key="rigid_body",
        )


# ---------------------------------------------------------------------------------------------
# small rotation helpers (NaN-tolerant: occluded frames stay NaN)


def _matrix_from_quat_wxyz(q: Array) -> Array:
    q = np.asarray(q, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _quat_wxyz_from_matrix(R: Array) -> Array:
    """Unit quaternions (w >= 0) of rotation matrices; NaN matrices give NaN quaternions."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    ok = np.all(np.isfinite(R), axis=(1, 2))
    out = np.full((R.shape[0], 4), np.nan)
    if np.any(ok):
        xyzw = Rotation.from_matrix(R[ok]).as_quat()
        wxyz = np.c_[xyzw[:, 3], xyzw[:, :3]]
        out[ok] = wxyz * np.where(wxyz[:, :1] < 0, -1.0, 1.0)
    return out


def _signed_permutation(A: ArrayLike, key: str = "R_world_motive") -> Array:
    try:
        M = np.asarray(A, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("must be a numeric 3x3 matrix", key=key) from None
    if M.shape != (3, 3):
        raise InputError(f"expected shape (3, 3), received {M.shape}", key=key)
    is_perm = (
        np.all(np.isin(M, (-1.0, 0.0, 1.0)))
        and np.all(np.count_nonzero(M, axis=0) == 1)
        and np.all(np.count_nonzero(M, axis=1) == 1)
    )
    if not is_perm:
        raise InputError(
            f"must be a signed permutation matrix (one +-1 per row and column), received "
            f"{M.tolist()}",
            key=key,
        )
    if np.linalg.det(M) < 0:
        raise InputError(
            "must be a proper rotation (det +1): Motive's frame is right-handed and a "
            f"reflection would make the world frame left-handed; received {M.tolist()}",
            key=key,
        )
    return M


def _axes_for(up_axis: str | None, axes: ArrayLike | None) -> Array:
    if up_axis is not None and axes is not None:
        raise InputError("give up_axis or axes, not both", key="axes")
    if axes is not None:
        return _signed_permutation(axes, "axes")
    if up_axis is None or up_axis == "z":
        return np.eye(3)
    if up_axis == "y":
        return np.array(R_ZUP_YUP)
    raise InputError(f"must be 'y', 'z' or None, received {up_axis!r}", key="up_axis")


def _rotate_points(A: Array, positions: ArrayLike) -> Array:
    """Positions (..., 3) expressed in a frame rotated by A: ``p' = A p``."""
    return np.asarray(positions, dtype=np.float64) @ A.T


def _rotate_quats(A: Array, quat_wxyz: ArrayLike) -> Array:
    """Orientations (..., 4) in a frame rotated by A (det +1): ``R' = A R A^T``.

    For a rotation ``A``, conjugation maps the quaternion's vector part ``v -> A v`` and
    keeps the scalar part (and the sign of the quaternion).
    """
    q = np.array(quat_wxyz, dtype=np.float64)
    q[..., 1:] = q[..., 1:] @ A.T
    return q


# ---------------------------------------------------------------------------------------------
# reading


@dataclass
class _Column:
    index: int
    type: str
    name: str
    id: str
    parent: str
    component: str
    axis: str

    def label(self) -> str:
        text = " ".join(x for x in (self.name, self.component, self.axis) if x)
        return f"{text} (column {self.index + 1})"


def _cell(row: list[str], j: int) -> str:
    return row[j].strip() if j < len(row) else ""


def _read_rows(path: Path) -> list[tuple[int, list[str]]]:
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            return [(reader.line_num, row) for row in reader]
    except UnicodeDecodeError as exc:
        raise InputError(f"not a UTF-8 text file ({exc.reason})", file=str(path)) from None
    except csv.Error as exc:
        raise InputError(f"not a CSV file ({exc})", file=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=str(path)) from None


def _parse_metadata(path: Path, row: list[str]) -> dict[str, str]:
    if not row or row[0].strip() != "Format Version":
        raise InputError(
            "expected the Motive header line 'Format Version,<version>,Take Name,...'; "
            f"found {','.join(row[:4])!r}",
            file=str(path),
            line=1,
        )
    meta: dict[str, str] = {}
    for k in range(0, len(row), 2):
        key = row[k].strip()
        if key:
            meta[key] = row[k + 1].strip() if k + 1 < len(row) else ""
    version = meta.get("Format Version", "")
    if not version.startswith("1."):
        raise InputError(
            f"unsupported Format Version {version!r}; supported: 1.x (1.2x tested)",
            file=str(path),
            line=1,
            key="Format Version",
        )
    rot = meta.get("Rotation Type")
    if rot is None:
        raise InputError(
            "header has no 'Rotation Type'", file=str(path), line=1, key="Rotation Type"
        )
    if rot.lower() != "quaternion":
        raise InputError(
            f"unsupported Rotation Type {rot!r}; re-export from Motive with Rotation Type "
            "'Quaternion' (Euler angle orders are not read)",
            file=str(path),
            line=1,
            key="Rotation Type",
        )
    return meta


def _length_factor(path: Path, meta: Mapping[str, str]) -> float:
    unit = meta.get("Length Units")
    if unit is None:
        raise InputError("header has no 'Length Units'", file=str(path), line=1, key="Length Units")
    for name, factor in LENGTH_UNITS.items():
        if unit.lower() == name.lower():
            return factor
    raise InputError(
        f"unsupported Length Units {unit!r}; supported: {list(LENGTH_UNITS)}",
        file=str(path),
        line=1,
        key="Length Units",
    )


def _frame_rate(path: Path, meta: Mapping[str, str]) -> float | None:
    for key in ("Export Frame Rate", "Capture Frame Rate"):
        if key in meta:
            try:
                rate = float(meta[key])
            except ValueError:
                rate = math.nan
            if not (rate > 0 and math.isfinite(rate)):
                raise InputError(
                    f"must be a positive number, found {meta[key]!r}",
                    file=str(path),
                    line=1,
                    key=key,
                )
            return rate
    return None


def _parse_header_rows(
    path: Path, rows: list[tuple[int, list[str]]]
) -> tuple[list[_Column], int, int, dict[str, int]]:
    """Data columns, number of cells per row, index of the first data row, header lines."""
    labelled: dict[str, tuple[int, list[str]]] = {}
    components: tuple[int, list[str]] | None = None
    axis_row: tuple[int, list[str]] | None = None
    k = 1
    while k < len(rows):
        line, row = rows[k]
        k += 1
        if not any(c.strip() for c in row):
            continue
        first = _cell(row, 0)
        if first == "Frame":
            axis_row = (line, row)
            break
        label = _cell(row, 1)
        if first:
            raise InputError(
                f"unexpected header row starting {first!r}; expected ',Type,...', ',Name,...', "
                "',ID,...', ',Parent,...', the component row or 'Frame,Time (Seconds),...'",
                file=str(path),
                line=line,
            )
        if label in ("Type", "Name", "ID", "Parent"):
            labelled[label] = (line, row)
        elif label == "":
            if components is not None:
                raise InputError("two component rows", file=str(path), line=line)
            components = (line, row)
        else:
            raise InputError(f"unknown header row label {label!r}", file=str(path), line=line)
    last_line = rows[-1][0] if rows else 1
    if axis_row is None:
        raise InputError(
            "no axis row 'Frame,Time (Seconds),X,Y,Z,...' found", file=str(path), line=last_line
        )
    a_line, axes = axis_row
    for label in ("Type", "Name"):
        if label not in labelled:
            raise InputError(
                f"missing the ',{label},...' header row above the axis row",
                file=str(path),
                line=a_line,
            )
    if components is None:
        raise InputError(
            "missing the component row (',,Rotation,...,Position,...') above the axis row",
            file=str(path),
            line=a_line,
        )
    if _cell(axes, 1) != _TIME_LABEL:
        raise InputError(
            f"expected {_TIME_LABEL!r}, found {_cell(axes, 1)!r}",
            file=str(path),
            line=a_line,
            column="2",
        )
    type_row = labelled["Type"][1]
    start = 2
    while start < len(axes) and not _cell(type_row, start):
        start += 1  # extra time columns (e.g. a timecode) have no asset type
    name_row = labelled["Name"][1]
    id_row = labelled.get("ID", (0, []))[1]
    parent_row = labelled.get("Parent", (0, []))[1]
    comp_row = components[1]
    columns = []
    for j in range(start, len(axes)):
        col = _Column(
            index=j,
            type=_cell(type_row, j),
            name=_cell(name_row, j),
            id=_cell(id_row, j),
            parent=_cell(parent_row, j),
            component=_cell(comp_row, j),
            axis=_cell(axes, j),
        )
        if not col.type and not col.name and not col.component and not col.axis:
            continue  # a trailing empty column
        if not col.type or not col.name:
            raise InputError(
                "data column without asset type or name",
                file=str(path),
                line=labelled["Type" if not col.type else "Name"][0],
                column=str(j + 1),
            )
        columns.append(col)
    lines = {label: line for label, (line, _) in labelled.items()}
    lines["components"] = components[0]
    lines["axis"] = a_line
    return columns, len(axes), k, lines


def _parse_numbers(
    path: Path,
    data: list[tuple[int, list[str]]],
    ncols: int,
    use: Sequence[int],
    labels: Sequence[str],
) -> Array:
    """Cells of the columns ``use`` as floats (empty -> NaN), others NaN.

    Raises one InputError naming the first bad cell and listing every bad cell.
    """
    for line, row in data:
        if len(row) < ncols or any(c.strip() for c in row[ncols:]):
            raise InputError(f"expected {ncols} cells, found {len(row)}", file=str(path), line=line)
    cols = list(use)
    cells = np.array([[row[j] for j in cols] for _, row in data], dtype=str)
    cells = np.char.strip(cells.reshape(len(data), len(cols)))
    empty = cells == ""
    try:
        parsed = np.where(empty, "nan", cells).astype(np.float64)
        bad = np.isinf(parsed)
    except ValueError:
        parsed = np.full(cells.shape, np.nan)
        bad = np.zeros(cells.shape, dtype=bool)
        for r, c in zip(*np.nonzero(~empty), strict=True):
            try:
                parsed[r, c] = float(cells[r, c])
            except ValueError:
                bad[r, c] = True
        bad |= np.isinf(parsed)
    if np.any(bad):
        where = np.argwhere(bad)
        problems = [
            f"line {data[r][0]}, column {labels[cols[c]]!r}: {cells[r, c]!r}" for r, c in where
        ]
        r, c = where[0]
        more = f" ({len(problems)} bad cells in all)" if len(problems) > 1 else ""
        raise InputError(
            f"not a finite number: {cells[r, c]!r}{more}",
            file=str(path),
            line=data[r][0],
            column=labels[cols[c]],
            problems=problems,
        )
    values = np.full((len(data), ncols), np.nan)
    values[:, cols] = parsed
    return values


def read_motive_csv(
    path: PathLike,
    *,
    up_axis: Literal["y", "z"] | None = None,
    axes: ArrayLike | None = None,
) -> MotiveTake:
    """Read an OptiTrack Motive CSV export (format 1.2x, ``Rotation Type`` Quaternion).

    Parameters
    ----------
    path : str or path-like
        The ``.csv`` file exported by Motive.
    up_axis : {"y", "z", None}, optional
        The file's up axis. ``"y"`` (Motive's default) converts to a Z-up world with
        :data:`R_ZUP_YUP`: positions ``(x, y, z) -> (x, -z, y)``, rotations ``R -> A R A^T``.
        ``"z"`` or ``None`` keeps the file's axes.
    axes : array_like, shape (3, 3), optional
        Explicit axis change instead of ``up_axis``: a signed permutation matrix with
        ``det = +1``, ``p_world = axes @ p_motive``.

    Returns
    -------
    MotiveTake
        Times [s], frame numbers, frame rate [Hz] and, per rigid body, positions [m],
        ``quat_wxyz``, mean marker error [m] and marker positions [m]; NaN where occluded.
        Marker columns of type ``Rigid Body Marker`` go to ``solved_markers``, labelled
        ``Marker`` columns to ``markers`` of their body (by the ``Parent`` row or the
        ``"<body>:"`` name prefix), the rest to ``MotiveTake.markers``. Other asset types
        (bones, skeletons) and components (marker quality) are skipped.

    Raises
    ------
    InputError
        Missing or malformed header rows, an unsupported ``Rotation Type`` (Euler angles) or
        ``Length Units``, rows of the wrong length, non-numeric cells, non-increasing time;
        the message names the file, line and column.
    """
    p = Path(path)
    A = _axes_for(up_axis, axes)
    rows = _read_rows(p)
    if not rows:
        raise InputError("empty file", file=str(p), line=1)
    meta = _parse_metadata(p, rows[0][1])
    factor = _length_factor(p, meta)
    rate = _frame_rate(p, meta)
    columns, ncols, first_data, header_lines = _parse_header_rows(p, rows)
    data = [(line, row) for line, row in rows[first_data:] if any(c.strip() for c in row)]
    if not data:
        raise InputError("no data rows after the header", file=str(p), line=rows[-1][0])
    labels = ["Frame", _TIME_LABEL] + [""] * (ncols - 2)
    for c in columns:
        labels[c.index] = c.label()
    for j in range(2, ncols):
        labels[j] = labels[j] or f"column {j + 1}"
    use = [0, 1] + [c.index for c in columns]
    values = _parse_numbers(p, data, ncols, use, labels)

    frames_f = values[:, 0]
    time = values[:, 1]
    for j, arr in ((0, frames_f), (1, time)):
        bad = ~np.isfinite(arr) | ((arr != np.round(arr)) if j == 0 else False)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            what = "an integer frame number" if j == 0 else "a time [s]"
            raise InputError(
                f"expected {what}, found {data[i][1][j]!r}",
                file=str(p),
                line=data[i][0],
                column=labels[j],
            )
    step = np.diff(time)
    if np.any(step <= 0):
        i = int(np.flatnonzero(step <= 0)[0]) + 1
        raise InputError(
            f"time must increase strictly; {time[i]} s follows {time[i - 1]} s",
            file=str(p),
            line=data[i][0],
            column=_TIME_LABEL,
        )

    # group columns by asset, keep file order
    assets: dict[tuple[str, str, str], dict[tuple[str, str], int]] = {}
    parents: dict[tuple[str, str, str], str] = {}
    for c in columns:
        key = (c.type, c.name, c.id)
        slots = assets.setdefault(key, {})
        parents.setdefault(key, c.parent)
        slot = (c.component, c.axis)
        if slot in slots:
            raise InputError(
                f"duplicate column {c.component} {c.axis} for {c.type} {c.name!r}",
                file=str(p),
                line=header_lines["axis"],
                column=c.label(),
            )
        slots[slot] = c.index

    def pick(key: tuple[str, str, str], component: str, xyz: str, scale: float) -> Array:
        slots = assets[key]
        missing = [a for a in xyz if (component, a) not in slots]
        if missing:
            raise InputError(
                f"{key[0]} {key[1]!r} has no {component} {'/'.join(missing)} column",
                file=str(p),
                line=header_lines["axis"],
            )
        return values[:, [slots[(component, a)] for a in xyz]] * scale

    body_keys = [k for k in assets if k[0] == _RIGID_BODY]
    body_names = [k[1] for k in body_keys]
    dup = sorted({x for x in body_names if body_names.count(x) > 1})
    if dup:
        raise InputError(
            f"duplicate rigid-body names {dup}", file=str(p), line=header_lines["Name"]
        )
    measured: dict[str, dict[str, Array]] = {n: {} for n in body_names}
    solved: dict[str, dict[str, Array]] = {n: {} for n in body_names}
    free: dict[str, Array] = {}
    for key in assets:
        kind, name, _ = key
        if kind not in (_RIGID_BODY_MARKER, _MARKER):
            continue
        pos = _rotate_points(A, pick(key, "Position", "XYZ", factor))
        parent = parents[key] or (name.split(":", 1)[0] if ":" in name else "")
        if parent in measured:
            short = name[len(parent) + 1 :] if name.startswith(parent + ":") else name
            (solved if kind == _RIGID_BODY_MARKER else measured)[parent][short] = pos
        else:
            free[name] = pos
    bodies = []
    for key in body_keys:
        _, name, asset_id = key
        xyzw = pick(key, "Rotation", "XYZW", 1.0)
        pos = _rotate_points(A, pick(key, "Position", "XYZ", factor))
        quat = _rotate_quats(A, xyzw[:, [3, 0, 1, 2]])
        err = None
        for comp in _MARKER_ERROR_COMPONENTS:
            slots = assets[key]
            hit = [j for (cc, _), j in slots.items() if cc == comp]
            if hit:
                err = values[:, hit[0]] * factor
                break
        bodies.append(
            MotiveRigidBody(
                name=name,
                id=asset_id,
                positions=pos,
                quat_wxyz=quat,
                mean_marker_error=err,
                markers=measured[name],
                solved_markers=solved[name],
            )
        )
    return MotiveTake(
        time=time,
        frames=frames_f.astype(np.int64),
        rigid_bodies=tuple(bodies),
        frame_rate=rate,
        markers=free,
        metadata=meta,
        R_world_motive=A,
        source=str(p),
    )


# ---------------------------------------------------------------------------------------------
# writing


def _atomic_write_text(path: Path, text: str) -> None:
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_motive_csv(
    path: PathLike,
    take: MotiveTake,
    *,
    length_units: str = "Meters",
    decimals: int | None = None,
    format_version: str = "1.23",
) -> None:
    """Write a take as a Motive CSV export (format 1.23), atomically.

    The inverse of :func:`read_motive_csv`: positions and rotations are turned back into
    Motive's frame with ``take.R_world_motive`` (so a take built in a Z-up world with
    ``R_world_motive=R_ZUP_YUP`` is written Y-up, as Motive would, and reads back with
    ``up_axis="y"``). NaN values are written as empty cells (occlusions).

    Parameters
    ----------
    path : str or path-like
        Output file; replaced atomically (temporary file, then ``os.replace``).
    take : MotiveTake
        What to write. Rigid bodies are written with Rotation X, Y, Z, W, Position X, Y, Z
        and Mean Marker Error; their ``solved_markers`` as ``Rigid Body Marker`` and their
        ``markers`` as labelled ``Marker`` columns named ``"<body>:<marker>"``; the take's
        ``markers`` as ``Marker`` columns.
    length_units : {"Meters", "Centimeters", "Millimeters"}
        Unit of lengths in the file.
    decimals : int, optional
        Fixed decimals per value (Motive writes 6). Default: shortest repr that reads back
        to the same float.
    format_version : str
        Value of the ``Format Version`` header field.
    """
    if not isinstance(take, MotiveTake):
        raise InputError(f"expected a MotiveTake, received {type(take).__name__}", key="take")
    match = [u for u in LENGTH_UNITS if u.lower() == str(length_units).lower()]
    if not match:
        raise InputError(
            f"must be one of {list(LENGTH_UNITS)}, received {length_units!r}", key="length_units"
        )
    unit = match[0]
    scale = 1.0 / LENGTH_UNITS[unit]
    A_inv = np.asarray(take.R_world_motive).T
    n = take.n_frames

    def fmt(x: float) -> str:
        if not math.isfinite(x):
            return ""
        return f"{x:.{decimals}f}" if decimals is not None else repr(float(x))

    header: list[list[str]] = [[""] * 2 for _ in range(4)] + [["Frame", _TIME_LABEL]]
    blocks: list[Array] = []

    def add(
        kind: str, name: str, asset_id: str, comps: Sequence[tuple[str, str]], block: Array
    ) -> None:
        for comp, axis in comps:
            header[0].append(kind)
            header[1].append(name)
            header[2].append(asset_id)
            header[3].append(comp)
            header[4].append(axis)
        blocks.append(block)

    xyz = [("Position", a) for a in "XYZ"]
    for body in take.rigid_bodies:
        pos = _rotate_points(A_inv, body.positions)
        quat = _rotate_quats(A_inv, body.quat_wxyz)
        err = np.asarray(body.mean_marker_error, dtype=np.float64)
        comps = [("Rotation", a) for a in "XYZW"] + xyz + [("Mean Marker Error", "")]
        add(
            _RIGID_BODY,
            body.name,
            body.id,
            comps,
            np.c_[quat[:, 1:], quat[:, 0], pos * scale, err * scale],
        )
    for body in take.rigid_bodies:
        for mname, mpos in (body.solved_markers or {}).items():
            add(
                _RIGID_BODY_MARKER,
                f"{body.name}:{mname}",
                body.id,
                xyz,
                _rotate_points(A_inv, mpos) * scale,
            )
    for body in take.rigid_bodies:
        for mname, mpos in (body.markers or {}).items():
            add(_MARKER, f"{body.name}:{mname}", "", xyz, _rotate_points(A_inv, mpos) * scale)
    for mname, mpos in (take.markers or {}).items():
        add(_MARKER, mname, "", xyz, _rotate_points(A_inv, mpos) * scale)

    meta: dict[str, str] = {
        "Format Version": format_version,
        "Take Name": "",
        "Take Notes": "",
        "Capture Frame Rate": "",
        "Export Frame Rate": "",
        "Capture Start Time": "",
        "Total Frames in Take": "",
        "Total Exported Frames": "",
        "Rotation Type": "Quaternion",
        "Length Units": unit,
        "Coordinate Space": "Global",
    }
    meta.update(take.metadata or {})
    rate = float(take.frame_rate) if take.frame_rate is not None else math.nan
    rate_text = f"{rate:.6f}" if math.isfinite(rate) else ""
    meta.update(
        {
            "Format Version": format_version,
            "Capture Frame Rate": meta["Capture Frame Rate"] or rate_text,
            "Export Frame Rate": rate_text,
            "Total Exported Frames": str(n),
            "Total Frames in Take": meta["Total Frames in Take"] or str(n),
            "Rotation Type": "Quaternion",
            "Length Units": unit,
        }
    )
    values = np.concatenate(blocks, axis=1) if blocks else np.zeros((n, 0))

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\r\n")
    writer.writerow([x for kv in meta.items() for x in kv])
    writer.writerow([])
    header[0][1], header[1][1], header[2][1] = "Type", "Name", "ID"
    writer.writerows(header)
    frames = np.asarray(take.frames)
    time = np.asarray(take.time)
    for i in range(n):
        writer.writerow([str(int(frames[i])), fmt(time[i]), *map(fmt, values[i].tolist())])
    _atomic_write_text(Path(path), buf.getvalue())


# ---------------------------------------------------------------------------------------------
# poses in the robot base


def _as_transforms(T: ArrayLike, name: str, n: int | None = None) -> Array:
    try:
        arr = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("must be numeric, shape (F, 4, 4)", key=name) from None
    if arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise InputError(f"expected shape (F, 4, 4) or (4, 4), received {arr.shape}", key=name)
    if n is not None and arr.shape[0] not in (1, n):
        raise InputError(f"expected {n} (or 1) transforms, received {arr.shape[0]}", key=name)
    if np.any(np.isinf(arr)):
        raise InputError("must not hold infinite values", key=name)
    ok = np.all(np.isfinite(arr), axis=(1, 2))
    if np.any(ok):
        good = arr[ok]
        last = np.abs(good[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
        R = good[:, :3, :3]
        orth = np.abs(np.einsum("fji,fjk->fik", R, R) - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(R)
        bad = (last > 1e-9) | (orth > 1e-6) | (det < 0)
        if np.any(bad):
            i = int(np.flatnonzero(ok)[np.flatnonzero(bad)[0]])
            raise InputError(
                f"transform {i} is not rigid (rotation orthonormal with det +1, last row "
                "[0, 0, 0, 1])",
                key=name,
            )
    return arr


def _invert(T: Array) -> Array:
    Ti = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    Ti[..., 3, 3] = 1.0
    return Ti


def probe_pose_in_base(
    T_mocap_base: ArrayLike, T_mocap_probe: ArrayLike, T_probe_ee: ArrayLike | None = None
) -> Array:
    """End-effector poses in the robot base frame from mocap poses of the base and the probe.

    ``T_base_ee = inv(T_mocap_base) @ T_mocap_probe @ T_probe_ee`` (paper, sec. 5.1, Fig. 9:
    the base markers synchronise the optical frame with the manipulator base, the cross-shaped
    probe gives the end-effector frame).

    Parameters
    ----------
    T_mocap_base : array_like, shape (F, 4, 4) or (4, 4)
        Pose of the robot-base rigid body in the mocap world [m]; one pose is broadcast
        (e.g. an average over a static recording).
    T_mocap_probe : array_like, shape (F, 4, 4)
        Pose of the probe rigid body in the mocap world [m].
    T_probe_ee : array_like, shape (4, 4), optional
        End-effector frame in the probe frame, known from the probe design. Default identity.

    Returns
    -------
    ndarray, shape (F, 4, 4)
        ``T_base_ee`` [m]. NaN (occluded) input frames give NaN output frames.

    Raises
    ------
    InputError
        Wrong shapes, infinite values, or finite transforms that are not rigid.
    """
    probe = _as_transforms(T_mocap_probe, "T_mocap_probe")
    base = _as_transforms(T_mocap_base, "T_mocap_base", probe.shape[0])
    if T_probe_ee is None:
        ee = np.eye(4)
    else:
        ee = _as_transforms(T_probe_ee, "T_probe_ee", 1)[0]
        if not np.all(np.isfinite(ee)):
            raise InputError("must be finite", key="T_probe_ee")
    return np.asarray(_invert(base) @ probe @ ee, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class MarkerPoseFit:
    """Result of :func:`pose_from_markers`.

    Attributes
    ----------
    T_world_body : ndarray, shape (F, 4, 4)
        Pose of the body frame in the world [m]; NaN in frames with fewer than 3 visible
        non-collinear markers.
    residuals : ndarray, shape (F, M)
        Distance of each measured marker from its fitted position [m]; NaN if occluded.
    rms : ndarray, shape (F,)
        Root mean square of the visible residuals per frame [m].
    n_visible : ndarray of int, shape (F,)
        Markers used per frame.
    """

    T_world_body: Array
    residuals: Array
    rms: Array
    n_visible: NDArray[np.int64]


def pose_from_markers(
    markers_world: ArrayLike | Mapping[str, ArrayLike],
    layout_body: ArrayLike | Mapping[str, ArrayLike],
) -> MarkerPoseFit:
    """Rigid-body poses from measured marker positions and the known marker layout.

    Per frame, the rigid transform best mapping the layout onto the visible measured markers
    (:func:`kincal.registration.register_points`, Kabsch with reflection fix).

    Parameters
    ----------
    markers_world : array_like, shape (F, M, 3) or (M, 3), or mapping name -> (F, 3)
        Measured marker positions in the world [m]; NaN rows are occlusions. With mappings,
        markers are matched by name (e.g. ``MotiveRigidBody.markers``).
    layout_body : array_like, shape (M, 3), or mapping name -> (3,)
        Marker positions in the body frame from the design [m].

    Returns
    -------
    MarkerPoseFit
        ``T_world_body`` (F, 4, 4), per-marker residuals (F, M) [m], rms (F,) [m], markers
        used (F,). Residual columns follow ``layout_body``'s order.

    Raises
    ------
    InputError
        Shape mismatch, marker names missing from ``markers_world``, fewer than 3 markers in
        the layout, a collinear layout, or infinite values.
    """
    if isinstance(layout_body, Mapping):
        names = list(layout_body)
        layout = np.array([np.asarray(layout_body[k], dtype=np.float64) for k in names])
        if not isinstance(markers_world, Mapping):
            raise InputError("must be a mapping when layout_body is one", key="markers_world")
        missing = [k for k in names if k not in markers_world]
        if missing:
            raise InputError(
                f"markers {missing} of the layout are not measured; available: "
                f"{list(markers_world)}",
                key="markers_world",
            )
        meas = np.stack([np.asarray(markers_world[k], dtype=np.float64) for k in names], axis=1)
    else:
        if isinstance(markers_world, Mapping):
            raise InputError("must be an array when layout_body is one", key="markers_world")
        layout = np.asarray(layout_body, dtype=np.float64)
        meas = np.asarray(markers_world, dtype=np.float64)
    if layout.ndim != 2 or layout.shape[1] != 3 or layout.shape[0] < 3:
        raise InputError(
            f"expected shape (M, 3) with M >= 3, received {layout.shape}", key="layout_body"
        )
    if not np.all(np.isfinite(layout)):
        raise InputError("must be finite", key="layout_body")
    if meas.ndim == 2:
        meas = meas[None]
    if meas.ndim != 3 or meas.shape[1:] != layout.shape:
        raise InputError(
            f"expected shape (F, {layout.shape[0]}, 3), received {meas.shape}", key="markers_world"
        )
    if np.any(np.isinf(meas)):
        raise InputError("must not hold infinite values", key="markers_world")
    extent = np.linalg.svd(layout - layout.mean(axis=0), compute_uv=False)
    if not extent[1] > 1e-9 * extent[0]:
        raise InputError("markers are collinear; need 3 non-collinear markers", key="layout_body")
    valid = np.all(np.isfinite(meas), axis=2)
    R, t, residuals = _register_batch(layout, meas, valid)
    T = np.zeros((meas.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    n_visible = valid.sum(axis=1)
    with np.errstate(invalid="ignore"):
        sq = np.where(np.isnan(residuals), 0.0, residuals**2).sum(axis=1)
        rms = np.where(np.isfinite(t[:, 0]), np.sqrt(sq / np.maximum(n_visible, 1)), np.nan)
    return MarkerPoseFit(
        T_world_body=T, residuals=residuals, rms=rms, n_visible=n_visible.astype(np.int64)
    )


# ---------------------------------------------------------------------------------------------
# import: take + joints -> dataset

#: Lever arm [m] of the virtual points along the probe axes whose speeds detect rotation of
#: the probe in :func:`import_motive` (so the probe speed threshold of 0.5 mm/s also bounds
#: the angular speed by 0.5 mm/s / 0.1 m = 5 mrad/s).
PROBE_LEVER_M = 0.1

_JOINT_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "m": 1.0, "mm": 1e-3}
_TIME_COLUMNS = ("t_s", "time_s")


@dataclass(frozen=True, eq=False)
class MotiveImport:
    """Result of :func:`import_motive`.

    Attributes
    ----------
    dataset : kincal.dataset.Dataset
        One row per matched static pose: joint values and ``T_base_ee`` [m].
    take : MotiveTake
        The take as read (after the axis change).
    plateaus : Plateaus
        Static stretches of the probe in the base frame.
    poses : PlateauPoses
        Mean probe (end-effector) pose in the base per probe plateau, with spreads.
    matched : ndarray of int, shape (N,)
        For each dataset row, the index of its probe plateau.
    joint_rows : ndarray of int, shape (N,)
        For each dataset row, the joints-file row (ordered file) or joint plateau (timed).
    T_mocap_base : ndarray, shape (4, 4)
        Base pose used, averaged over the take [m]; NaN with ``static_base=False``.
    base_spread_m : float
        Largest distance of a base-body position sample from its mean [m]; NaN with
        ``static_base=False``.
    """

    dataset: Dataset
    take: MotiveTake
    plateaus: Plateaus
    poses: PlateauPoses
    matched: NDArray[np.int64]
    joint_rows: NDArray[np.int64]
    T_mocap_base: Array
    base_spread_m: float


def _read_joints_csv(path: Path) -> tuple[Array | None, Array, tuple[str, ...] | None]:
    """Joint file: header ``[id,] [t_s,] q1_<unit>, ..., qn_<unit>``; unit rad/deg/m/mm."""
    rows = _read_rows(path)
    rows = [(line, r) for line, r in rows if any(c.strip() for c in r)]
    if not rows:
        raise InputError("empty joints file", file=str(path), line=1)
    h_line, header = rows[0]
    names = [c.strip() for c in header]
    time_col = next((j for j, c in enumerate(names) if c in _TIME_COLUMNS), None)
    id_col = names.index("id") if "id" in names else None
    joint_cols: list[tuple[int, int, float]] = []
    for j, c in enumerate(names):
        if j in (time_col, id_col):
            continue
        stem, _, unit = c.partition("_")
        if not (stem.startswith("q") and stem[1:].isdigit()) or unit not in _JOINT_UNITS:
            raise InputError(
                "expected columns [id,] [t_s,] q1_rad .. qn_rad (or _deg, prismatic _m/_mm)",
                file=str(path),
                line=h_line,
                column=c,
            )
        joint_cols.append((int(stem[1:]), j, _JOINT_UNITS[unit]))
    joint_cols.sort()
    if not joint_cols or [k for k, _, _ in joint_cols] != list(range(1, len(joint_cols) + 1)):
        raise InputError(
            f"joint columns must be q1 .. qn, found {[names[j] for _, j, _ in joint_cols]}",
            file=str(path),
            line=h_line,
        )
    data = rows[1:]
    if not data:
        raise InputError("no data rows", file=str(path), line=h_line)
    cols = ([time_col] if time_col is not None else []) + [j for _, j, _ in joint_cols]
    labels = names + [""] * max(0, max(cols) + 1 - len(names))
    values = _parse_numbers(path, data, len(names), cols, labels)
    for col in cols:
        bad = np.flatnonzero(np.isnan(values[:, col]))
        if bad.size:
            raise InputError(
                "empty cell", file=str(path), line=data[int(bad[0])][0], column=names[col]
            )
    q = values[:, [j for _, j, _ in joint_cols]] * np.array([f for _, _, f in joint_cols])
    t = None
    if time_col is not None:
        t = values[:, time_col]
        step = np.diff(t)
        if np.any(step <= 0):
            i = int(np.flatnonzero(step <= 0)[0]) + 1
            raise InputError(
                "time must increase strictly",
                file=str(path),
                line=data[i][0],
                column=names[time_col],
            )
    ids = None if id_col is None else tuple(_cell(r, id_col) for _, r in data)
    return t, q, ids


def import_motive(
    take_path: PathLike,
    *,
    base: str,
    probe: str,
    joints_path: PathLike,
    out_path: PathLike | None = None,
    up_axis: Literal["y", "z"] | None = "y",
    T_probe_ee: ArrayLike | None = None,
    static_base: bool = True,
    time_offset_s: float = 0.0,
    probe_speed_max: float = PROBE_SPEED_MAX,
    joint_speed_max: float = JOINT_SPEED_MAX,
    min_duration_s: float = MIN_DURATION_S,
    window_s: float = WINDOW_S,
    max_gap_s: float = MAX_GAP_S,
    trim_s: float = 0.0,
    max_base_spread_m: float = 1e-3,
    degrees: bool = False,
    mm: bool = False,
) -> MotiveImport:
    """Build a calibration dataset from a Motive take and the robot's joint values.

    The probe pose in the base, ``T_base_ee = inv(T_mocap_base) T_mocap_probe T_probe_ee``
    (paper, sec. 5.1, Fig. 9), is segmented into static plateaus (:func:`find_plateaus` on
    the probe origin and on points :data:`PROBE_LEVER_M` along its axes) and averaged per
    plateau (:func:`average_poses`). Plateaus are matched to joint values:

    * joints file **without** a time column: one row per commanded pose, in the order
      visited; the number of rows must equal the number of probe plateaus;
    * joints file **with** a ``t_s`` (or ``time_s``) column: a continuous recording;
      joint plateaus (``joint_speed_max``) are matched to the probe plateau overlapping
      them most in time, after adding ``time_offset_s`` to the joint times. Unmatched
      plateaus on either side are dropped (see ``matched`` / ``joint_rows``).

    Parameters
    ----------
    take_path : str or path-like
        Motive CSV export (:func:`read_motive_csv`).
    base, probe : str
        Rigid-body names of the robot base markers and of the end-effector probe.
    joints_path : str or path-like
        CSV with header ``[id,] [t_s,] q1_rad, ..., qn_rad`` (``_deg``; prismatic ``_m`` /
        ``_mm``).
    out_path : str or path-like, optional
        Where to write the dataset CSV (``kincal.dataset.write_csv``, atomic).
    up_axis : {"y", "z", None}, default "y"
        Passed to :func:`read_motive_csv`. (The base frame cancels the world frame, so this
        only changes the frame of ``take``, not the dataset.)
    T_probe_ee : array_like, shape (4, 4), optional
        End-effector (tool) frame in the probe rigid-body frame [m]; default identity.
    static_base : bool, default True
        Average the base pose over the take (it must not move by more than
        ``max_base_spread_m``); False uses the base pose of each frame.
    time_offset_s : float, default 0
        Added to the joints-file times to put them on the take's clock [s].
    probe_speed_max : float, default 5e-4
        Probe speed threshold [m/s] (0.5 mm/s).
    joint_speed_max : float, default 1e-3
        Joint speed threshold [rad/s] (timed joints files only).
    min_duration_s, window_s, max_gap_s, trim_s : float
        Plateau settings, see :func:`find_plateaus`.
    max_base_spread_m : float, default 1e-3
        Largest tolerated base motion when ``static_base`` [m].
    degrees, mm : bool, default False
        Units of the written dataset CSV.

    Returns
    -------
    MotiveImport
        The dataset and what it was built from.

    Raises
    ------
    InputError
        Bad files, unknown body names, a moving base, or (ordered joints) a count mismatch
        between joint rows and probe plateaus, listing the plateau times.
    """
    from kincal.dataset import Dataset, write_csv

    take = read_motive_csv(take_path, up_axis=up_axis)
    T_base_body = take.rigid_body(base).transforms()
    T_probe = take.rigid_body(probe).transforms()
    t_joints, q_rows, ids = _read_joints_csv(Path(joints_path))

    visible = np.all(np.isfinite(T_base_body), axis=(1, 2))
    if not np.any(visible):
        raise InputError(f"the base rigid body {base!r} is never visible", file=take.source)
    if static_base:
        base_mean = mean_pose(T_base_body)
        T_mocap_base = base_mean.T_mean[0]
        spread = float(
            np.max(np.linalg.norm(T_base_body[visible, :3, 3] - T_mocap_base[:3, 3], axis=1))
        )
        if spread > max_base_spread_m:
            raise InputError(
                f"the base rigid body {base!r} moves by up to {spread * 1e3:.3g} mm during the "
                f"take (limit {max_base_spread_m * 1e3:.3g} mm); pass static_base=False to use "
                "its pose frame by frame",
                file=take.source,
                key="static_base",
            )
        base_arg: Array = T_mocap_base
    else:
        T_mocap_base = np.full((4, 4), np.nan)
        spread = math.nan
        base_arg = T_base_body
    # The axis change conjugates every body pose (T -> C T C^-1, as mocap_optitrack does), which
    # re-expresses the body frames too. The probe in the base must not depend on the world's
    # axes, so undo the conjugation on the relative pose before applying T_probe_ee.
    C = np.eye(4)
    C[:3, :3] = take.R_world_motive
    T_rel = probe_pose_in_base(base_arg, T_probe, None)
    T_base_ee = probe_pose_in_base(np.eye(4), C.T @ T_rel @ C, T_probe_ee)
    p = T_base_ee[:, :3, 3]
    levers = [p + PROBE_LEVER_M * T_base_ee[:, :3, k] for k in range(3)]
    found = find_plateaus(
        take.time,
        p,
        *levers,
        max_speed=probe_speed_max,
        min_duration_s=min_duration_s,
        window_s=window_s,
        max_gap_s=max_gap_s,
        trim_s=trim_s,
    )
    poses = average_poses(T_base_ee, found)

    def listing() -> str:
        return ", ".join(
            f"{a:.2f}-{b:.2f} s" for a, b in zip(found.t_start, found.t_end, strict=True)
        )

    if t_joints is None:
        if q_rows.shape[0] != len(found):
            raise InputError(
                f"{q_rows.shape[0]} joint rows but {len(found)} static probe poses in the take "
                f"({listing()}); adjust the plateau thresholds or the joints file",
                file=str(joints_path),
            )
        matched = np.arange(len(found), dtype=np.int64)
        joint_rows = np.arange(len(found), dtype=np.int64)
        q = q_rows
        row_ids = ids
    else:
        tj = t_joints + float(time_offset_s)
        jp = find_plateaus(
            tj,
            q_rows,
            max_speed=joint_speed_max,
            min_duration_s=min_duration_s,
            window_s=window_s,
            max_gap_s=max_gap_s,
            trim_s=trim_s,
        )
        pairs: list[tuple[int, int]] = []
        taken: set[int] = set()
        for k in range(len(jp)):
            overlap = np.minimum(found.t_end, jp.t_end[k]) - np.maximum(
                found.t_start, jp.t_start[k]
            )
            best = int(np.argmax(overlap)) if overlap.size else -1
            if best >= 0 and overlap[best] > 0 and best not in taken:
                pairs.append((best, k))
                taken.add(best)
        matched = np.array([a for a, _ in pairs], dtype=np.int64)
        joint_rows = np.array([b for _, b in pairs], dtype=np.int64)
        if matched.size == 0:
            raise InputError(
                f"no joint plateau overlaps a static probe pose ({listing()}); check time_offset_s",
                file=str(joints_path),
            )
        q = jp.mean[0][joint_rows]
        row_ids = None if ids is None else tuple(ids[int(jp.start[b])] for b in joint_rows)
    T_rows = poses.T_mean[matched]
    ok = np.all(np.isfinite(T_rows), axis=(1, 2))
    if not np.all(ok):
        raise InputError(
            f"static probe poses {np.flatnonzero(~ok).tolist()} have no visible samples",
            file=take.source,
        )
    if row_ids is None:
        row_ids = tuple(f"p{int(m)}" for m in matched)
    dataset = Dataset(q=q, T=T_rows, ids=row_ids, source=take.source)
    if out_path is not None:
        write_csv(out_path, dataset, degrees=degrees, mm=mm)
    return MotiveImport(
        dataset=dataset,
        take=take,
        plateaus=found,
        poses=poses,
        matched=matched,
        joint_rows=joint_rows,
        T_mocap_base=T_mocap_base,
        base_spread_m=spread,
    )
