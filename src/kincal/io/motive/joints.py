"""The joints file of :func:`kincal.io.motive.import_motive`: the robot's joint values.

Header ``[id,] [t_s,] q1_<unit>, ..., qn_<unit>`` with unit ``rad``/``deg`` (prismatic
``m``/``mm``); without a time column one row per commanded pose in the order visited, with one
a continuous recording.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from kincal.errors import InputError
from kincal.io.motive.cells import cell, parse_numbers, read_rows
from kincal.units import DEG, MM

__all__ = ["read_joints_csv"]

Array = NDArray[np.float64]

_JOINT_UNITS = {"rad": 1.0, "deg": DEG, "m": 1.0, "mm": MM}
_TIME_COLUMNS = ("t_s", "time_s")


def read_joints_csv(path: Path) -> tuple[Array | None, Array, tuple[str, ...] | None]:
    """Joint file: header ``[id,] [t_s,] q1_<unit>, ..., qn_<unit>``; unit rad/deg/m/mm.

    Returns the times [s] (``None`` without a time column), the joint values (N, n) in SI
    (rad, m) and the row ids (``None`` without an ``id`` column).
    """
    rows = read_rows(path)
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
    values = parse_numbers(path, data, len(names), cols, labels)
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
    ids = None if id_col is None else tuple(cell(r, id_col) for _, r in data)
    return t, q, ids
