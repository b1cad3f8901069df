"""Exports of a model for other tools and for people: URDF, model YAML, JSON, parameter table.

Every export records its provenance (:func:`provenance_record`): the kincal version, the source
model, the sha256 of the calibration input (the measurement file the parameters were identified
from) and the date (UTC, ISO 8601). The parameter table is printed as the paper prints
Tables 1, 3 and 4, in degrees and millimetres, with ``*`` for parameters that are not
identified. This module also turns validation statistics into millimetres and degrees for
display (SI inside, display units only here at the edge).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from datetime import datetime
from typing import Any, Literal

import numpy as np
import yaml

from kincal.io.model_file import robot_to_dict
from kincal.io.provenance import provenance_record
from kincal.io.urdf import urdf_from_robot
from kincal.model import Robot

__all__ = [
    "EXPORT_FORMATS",
    "display_error_statistics",
    "display_pose_accuracy",
    "export_robot",
    "parameter_table",
    "provenance_record",
]

ExportFormat = Literal["urdf", "yaml", "json", "table"]
#: the formats :func:`export_robot` writes
EXPORT_FORMATS: tuple[str, ...] = ("urdf", "yaml", "json", "table")


def _with_provenance(robot: Robot, prov: Mapping[str, Any]) -> dict[str, Any]:
    data = robot_to_dict(robot)
    meta = dict(data.get("metadata", {}))
    meta["provenance"] = dict(prov)
    data["metadata"] = meta
    return data


def _cell(value: float, decimals: int, width: int) -> str:
    v = round(value, decimals) + 0.0  # no "-0.000"
    return f"{v:{width}.{decimals}f}"


def parameter_table(
    robot: Robot,
    *,
    mark_unidentified: bool = True,
    provenance: Mapping[str, Any] | None = None,
) -> str:
    """The link parameters as the paper prints Tables 1, 3 and 4, in degrees and millimetres.

    Columns ``i, theta [deg], d [mm], a [mm], alpha [deg], beta [deg]`` (``theta`` is the offset
    ``theta_i^0`` of eq. 1); angles with 4 and lengths with 3 decimals. With
    ``mark_unidentified`` a parameter outside the identify mask is printed as ``*``, as in
    Tables 3-4 (for ARIA: ``d2`` and every ``beta`` but ``beta2``); without it every value is
    printed (Table 1 with a ``beta`` column). Base and tool follow as comment lines.
    """
    mask = robot.identify_mask
    head = ["i", "theta [deg]", "d [mm]", "a [mm]", "alpha [deg]", "beta [deg]"]
    widths = [3, 12, 11, 11, 12, 11]
    scale = [180.0 / math.pi, 1e3, 1e3, 180.0 / math.pi, 180.0 / math.pi]
    decimals = [4, 3, 3, 4, 4]
    lines = [
        f"# {robot.name}: Hayati/mDH parameters (paper Tables 1, 3, 4)"
        + ("; * = not identified" if mark_unidentified else "")
    ]
    if provenance:
        shown = ", ".join(f"{k}: {'none' if v is None else v}" for k, v in provenance.items())
        lines.append(f"# {shown}")
    lines.append("  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True)))
    for i in range(robot.n_joints):
        cells = [str(i + 1).rjust(widths[0])]
        for j in range(5):
            w = widths[j + 1]
            if mark_unidentified and not mask[5 * i + j]:
                cells.append("*".rjust(w))
            else:
                cells.append(_cell(float(robot.links[i, j]) * scale[j], decimals[j], w))
        lines.append("  ".join(cells))
    for label, frame in (("base", robot.base), ("tool", robot.tool)):
        xyz = ", ".join(f"{v * 1e3 + 0.0:.3f}" for v in frame[:3])
        rpy = ", ".join(f"{math.degrees(v) + 0.0:.4f}" for v in frame[3:])
        lines.append(f"# {label}: xyz [mm] = ({xyz}), rpy [deg] = ({rpy})")
    return "\n".join(lines) + "\n"


def export_robot(
    robot: Robot,
    fmt: ExportFormat,
    *,
    source: str | None = None,
    calibration_sha256: str | None = None,
    date: datetime | str | None = None,
    mark_unidentified: bool = True,
) -> str:
    """The text of ``robot`` in one export format, with its provenance.

    Parameters
    ----------
    robot : Robot
    fmt : {"urdf", "yaml", "json", "table"}
        ``urdf``: :func:`kincal.io.urdf.urdf_from_robot`; ``yaml``: the kincal model file
        (SI units, exact floats) with the provenance under ``metadata.provenance``; ``json``:
        the same mapping as JSON (``robot_from_dict(json.loads(text))`` reads it back);
        ``table``: :func:`parameter_table`, for people.
    source, calibration_sha256, date
        Provenance, see :func:`provenance_record`.
    mark_unidentified : bool
        For ``table``: ``*`` for parameters that are not identified.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"fmt: expected one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    prov = provenance_record(robot, source=source, calibration_sha256=calibration_sha256,
                             date=date)  # fmt: skip
    if fmt == "urdf":
        return urdf_from_robot(robot, provenance=prov)
    if fmt == "table":
        return parameter_table(robot, mark_unidentified=mark_unidentified, provenance=prov)
    if fmt == "yaml":
        # the model file (as dumps_robot writes it), with the provenance in its metadata
        return yaml.safe_dump(_with_provenance(robot, prov), sort_keys=False,
                              default_flow_style=None, width=100)  # fmt: skip
    return json.dumps(_with_provenance(robot, prov), indent=2, allow_nan=False) + "\n"


# -- validation statistics for display ------------------------------------------------------
def _mm(v: Any) -> Any:
    return (np.asarray(v, dtype=np.float64) * 1e3).tolist()


def _deg(v: Any) -> Any:
    return np.degrees(np.asarray(v, dtype=np.float64)).tolist()


def display_error_statistics(stats: Any) -> dict[str, Any]:
    """:class:`kincal.validation.ErrorStatistics` in millimetres and degrees, for display.

    Keys: ``n``, ``position_{mean,rms,p95,max}_mm``, ``orientation_{mean,rms,p95,max}_deg``,
    ``axis_mean`` and ``axis_std`` as mappings ``x_mm, y_mm, z_mm, rx_deg, ry_deg, rz_deg``.
    """
    out: dict[str, Any] = {"n": int(stats.n)}
    for k in ("mean", "rms", "p95", "max"):
        out[f"position_{k}_mm"] = _mm(getattr(stats, f"position_{k}"))
    for k in ("mean", "rms", "p95", "max"):
        out[f"orientation_{k}_deg"] = _deg(getattr(stats, f"orientation_{k}"))
    keys = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")
    for attr in ("axis_mean", "axis_std"):
        v = np.asarray(getattr(stats, attr), dtype=np.float64)
        shown = np.r_[v[:3] * 1e3, np.degrees(v[3:])]
        out[attr] = {k: float(x) for k, x in zip(keys, shown, strict=True)}
    return out


def display_pose_accuracy(result: Any) -> list[dict[str, Any]]:
    """:class:`kincal.validation.PoseAccuracyRepeatability` per pose, in mm and degrees.

    One mapping per commanded pose: ``pose_id``, ``n``, ``AP_P_mm``, ``AP_x_mm``, ``AP_y_mm``,
    ``AP_z_mm``, ``RP_l_mm``, ``AP_a_deg``, ``AP_b_deg``, ``AP_c_deg``, ``RP_a_deg``,
    ``RP_b_deg``, ``RP_c_deg`` (RP_a/b/c are the half-widths of +-3 S).
    """
    rows = []
    for k in range(len(result.pose_ids)):
        ap_xyz = _mm(result.ap_xyz[k])
        ap_abc = _deg(result.ap_abc[k])
        rp_abc = _deg(result.rp_abc[k])
        pid = result.pose_ids[k]
        rows.append({
            "pose_id": pid.item() if isinstance(pid, np.generic) else pid,
            "n": int(result.n[k]),
            "AP_P_mm": float(result.ap_p[k]) * 1e3,
            "AP_x_mm": ap_xyz[0], "AP_y_mm": ap_xyz[1], "AP_z_mm": ap_xyz[2],
            "RP_l_mm": float(result.rp_l[k]) * 1e3,
            "AP_a_deg": ap_abc[0], "AP_b_deg": ap_abc[1], "AP_c_deg": ap_abc[2],
            "RP_a_deg": rp_abc[0], "RP_b_deg": rp_abc[1], "RP_c_deg": rp_abc[2],
        })  # fmt: skip
    return rows
