"""The Motive CSV reader: an OptiTrack Motive export (format 1.2x) to a :class:`MotiveTake`.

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
Empty cells are occlusions and become NaN, never zero; so is a position of exactly 0, 0, 0 (and
a rigid body's all-zero quaternion), which is how some Motive exports write an occluded rigid body
or marker. The number of frames is counted from
the data rows (the header's frame counts describe the original take, not the export).

Motive's world frame is Y-up and right-handed. ``read_motive_csv(..., up_axis="y")`` turns it
into a Z-up frame as ROS ``mocap_optitrack`` does: positions ``(x, y, z) -> (x, -z, y)`` and
rotations conjugated by the same matrix :data:`R_ZUP_YUP`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kincal.errors import InputError
from kincal.io.motive.cells import cell, parse_numbers, read_rows
from kincal.io.motive.conventions import (
    LENGTH_UNITS,
    MARKER,
    MARKER_ERROR_COMPONENTS,
    RIGID_BODY,
    RIGID_BODY_MARKER,
    TIME_LABEL,
    axes_for,
    rotate_points,
    rotate_quats,
)
from kincal.io.motive.take import MotiveRigidBody, MotiveTake

__all__ = ["read_motive_csv"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]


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
        first = cell(row, 0)
        if first == "Frame":
            axis_row = (line, row)
            break
        label = cell(row, 1)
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
    if cell(axes, 1) != TIME_LABEL:
        raise InputError(
            f"expected {TIME_LABEL!r}, found {cell(axes, 1)!r}",
            file=str(path),
            line=a_line,
            column="2",
        )
    type_row = labelled["Type"][1]
    start = 2
    while start < len(axes) and not cell(type_row, start):
        start += 1  # extra time columns (e.g. a timecode) have no asset type
    name_row = labelled["Name"][1]
    id_row = labelled.get("ID", (0, []))[1]
    parent_row = labelled.get("Parent", (0, []))[1]
    comp_row = components[1]
    columns = []
    for j in range(start, len(axes)):
        col = _Column(
            index=j,
            type=cell(type_row, j),
            name=cell(name_row, j),
            id=cell(id_row, j),
            parent=cell(parent_row, j),
            component=cell(comp_row, j),
            axis=cell(axes, j),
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


def _occluded_zeros(points: Array, zeros: bool) -> Array:
    """``points`` (F, 3) with the rows of exactly 0, 0, 0 set to NaN when ``zeros``."""
    if zeros:
        points[np.all(points == 0.0, axis=1)] = np.nan
    return points


def read_motive_csv(
    path: PathLike,
    *,
    up_axis: Literal["y", "z"] | None = None,
    axes: ArrayLike | None = None,
    zeros_are_occlusions: bool = True,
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
    zeros_are_occlusions : bool, optional
        True (the default): a position of exactly 0, 0, 0 in the file, or a rigid body's
        quaternion of exactly 0, 0, 0, 0, is an occlusion (NaN), as some Motive exports write
        an occluded rigid body or marker. False keeps such values.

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
    A = axes_for(up_axis, axes)
    zeros = bool(zeros_are_occlusions)
    rows = read_rows(p)
    if not rows:
        raise InputError("empty file", file=str(p), line=1)
    meta = _parse_metadata(p, rows[0][1])
    factor = _length_factor(p, meta)
    rate = _frame_rate(p, meta)
    columns, ncols, first_data, header_lines = _parse_header_rows(p, rows)
    data = [(line, row) for line, row in rows[first_data:] if any(c.strip() for c in row)]
    if not data:
        raise InputError("no data rows after the header", file=str(p), line=rows[-1][0])
    labels = ["Frame", TIME_LABEL] + [""] * (ncols - 2)
    for c in columns:
        labels[c.index] = c.label()
    for j in range(2, ncols):
        labels[j] = labels[j] or f"column {j + 1}"
    use = [0, 1] + [c.index for c in columns]
    values = parse_numbers(p, data, ncols, use, labels)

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
            column=TIME_LABEL,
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

    body_keys = [k for k in assets if k[0] == RIGID_BODY]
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
        if kind not in (RIGID_BODY_MARKER, MARKER):
            continue
        pos = rotate_points(A, _occluded_zeros(pick(key, "Position", "XYZ", factor), zeros))
        parent = parents[key] or (name.split(":", 1)[0] if ":" in name else "")
        if parent in measured:
            short = name[len(parent) + 1 :] if name.startswith(parent + ":") else name
            (solved if kind == RIGID_BODY_MARKER else measured)[parent][short] = pos
        else:
            free[name] = pos
    bodies = []
    for key in body_keys:
        _, name, asset_id = key
        xyzw = pick(key, "Rotation", "XYZW", 1.0)
        raw_pos = pick(key, "Position", "XYZ", factor)
        hidden = zeros & (np.all(raw_pos == 0.0, axis=1) | np.all(xyzw == 0.0, axis=1))
        raw_pos[hidden] = np.nan
        xyzw[hidden] = np.nan
        pos = rotate_points(A, raw_pos)
        quat = rotate_quats(A, xyzw[:, [3, 0, 1, 2]])
        err = None
        for comp in MARKER_ERROR_COMPONENTS:
            slots = assets[key]
            hit = [j for (cc, _), j in slots.items() if cc == comp]
            if hit:
                err = values[:, hit[0]] * factor
                err[hidden] = np.nan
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
