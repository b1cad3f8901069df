"""The Motive CSV writer: a :class:`MotiveTake` to a Motive export (format 1.23), atomically.

The inverse of :func:`kincal.io.motive.read_motive_csv`, used to simulate takes and to test
the reader; NaN values (occlusions) become empty cells.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from kincal._files import write_text
from kincal.errors import InputError
from kincal.io.motive.conventions import (
    LENGTH_UNITS,
    MARKER,
    RIGID_BODY,
    RIGID_BODY_MARKER,
    TIME_LABEL,
    rotate_points,
    rotate_quats,
)
from kincal.io.motive.take import MotiveTake

__all__ = ["write_motive_csv"]

Array = NDArray[np.float64]
PathLike = str | os.PathLike[str]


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

    header: list[list[str]] = [[""] * 2 for _ in range(4)] + [["Frame", TIME_LABEL]]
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
        pos = rotate_points(A_inv, body.positions)
        quat = rotate_quats(A_inv, body.quat_wxyz)
        err = np.asarray(body.mean_marker_error, dtype=np.float64)
        comps = [("Rotation", a) for a in "XYZW"] + xyz + [("Mean Marker Error", "")]
        add(
            RIGID_BODY,
            body.name,
            body.id,
            comps,
            np.c_[quat[:, 1:], quat[:, 0], pos * scale, err * scale],
        )
    for body in take.rigid_bodies:
        for mname, mpos in (body.solved_markers or {}).items():
            add(
                RIGID_BODY_MARKER,
                f"{body.name}:{mname}",
                body.id,
                xyz,
                rotate_points(A_inv, mpos) * scale,
            )
    for body in take.rigid_bodies:
        for mname, mpos in (body.markers or {}).items():
            add(MARKER, f"{body.name}:{mname}", "", xyz, rotate_points(A_inv, mpos) * scale)
    for mname, mpos in (take.markers or {}).items():
        add(MARKER, mname, "", xyz, rotate_points(A_inv, mpos) * scale)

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
    write_text(path, buf.getvalue())
