"""Exports of a model for other tools and for people: URDF, model YAML, JSON, parameter table.

Every export records its provenance (:func:`provenance_record`): the kincal version, the source
model, the sha256 of the calibration input (the measurement file the parameters were identified
from) and the date (UTC, ISO 8601). The parameter table is printed as the paper prints
Tables 1, 3 and 4, in degrees and millimetres, with ``*`` for parameters that are not
identified. Every export checks its own output (:func:`check_export`): the text is read back
(URDF by an independent walk of its XML, YAML and JSON through the model file reader, the table
by parsing its cells) and compared with the model; a difference raises
:class:`ExportCheckError` before anything is written. This module also turns validation
statistics into millimetres and degrees for display (SI inside, display units only here at the
edge).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from kincal.errors import InputError
from kincal.io.model_file import loads_robot, robot_from_dict, robot_to_dict
from kincal.io.provenance import provenance_record
from kincal.io.urdf import urdf_from_robot
from kincal.io.urdf.export import (
    EXPORT_CHECK_TOL,
    ExportCheckError,
    check_joint_values,
    check_urdf_export,
    require_fk_match,
)
from kincal.kinematics import forward_kinematics
from kincal.model import Robot

__all__ = [
    "EXPORT_CHECK_TOL",
    "EXPORT_FORMATS",
    "ExportCheckError",
    "check_export",
    "compliance_table",
    "compliance_table_path",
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


#: the table's display scale (SI -> deg, mm) and decimals, per column theta, d, a, alpha, beta
_TABLE_SCALE = (180.0 / math.pi, 1e3, 1e3, 180.0 / math.pi, 180.0 / math.pi)
_TABLE_DECIMALS = (4, 3, 3, 4, 4)
_FRAME_RE = re.compile(r"^# (base|tool): xyz \[mm\] = \(([^)]*)\), rpy \[deg\] = \(([^)]*)\)$")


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
    scale, decimals = _TABLE_SCALE, _TABLE_DECIMALS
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
    check: bool = True,
) -> str:
    """The text of ``robot`` in one export format, with its provenance, checked.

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
    check : bool
        Read the text back and compare it with the model (:func:`check_export`).

    Raises
    ------
    ExportCheckError
        The text, read back, is not the model (``check``): nothing should be written.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"fmt: expected one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    prov = provenance_record(robot, source=source, calibration_sha256=calibration_sha256,
                             date=date)  # fmt: skip
    text = _render(robot, fmt, prov, mark_unidentified)
    if check:
        check_export(robot, fmt, text, provenance=prov, mark_unidentified=mark_unidentified)
    return text


def _render(robot: Robot, fmt: str, prov: Mapping[str, Any], mark_unidentified: bool) -> str:
    if fmt == "urdf":
        return urdf_from_robot(robot, provenance=prov)
    if fmt == "table":
        return parameter_table(robot, mark_unidentified=mark_unidentified, provenance=prov)
    if fmt == "yaml":
        # the model file (as dumps_robot writes it), with the provenance in its metadata
        return yaml.safe_dump(_with_provenance(robot, prov), sort_keys=False,
                              default_flow_style=None, width=100)  # fmt: skip
    return json.dumps(_with_provenance(robot, prov), indent=2, allow_nan=False) + "\n"


# -- the self-check -------------------------------------------------------------------------
def _check_model_file(robot: Robot, fmt: str, text: str, prov: Mapping[str, Any] | None) -> None:
    what = fmt.upper()
    try:
        back = loads_robot(text) if fmt == "yaml" else robot_from_dict(json.loads(text))
    except (InputError, ValueError) as exc:
        raise ExportCheckError(f"{what} self-check: the written text does not load back "
                               f"({exc}); nothing written") from None  # fmt: skip
    same = (back.n_joints == robot.n_joints and back.joint_types == robot.joint_types
            and back.joint_names == robot.joint_names
            and np.array_equal(back.limits, robot.limits)
            and np.array_equal(back.identify_mask, robot.identify_mask)
            and _same_mass_data(back, robot))  # fmt: skip
    if not same:
        raise ExportCheckError(f"{what} self-check failed: the model read back has other joints, "
                               "limits, identify mask, masses or compliances; nothing written")  # fmt: skip
    q = check_joint_values(robot)
    require_fk_match(what, forward_kinematics(back, q), forward_kinematics(robot, q), q.shape[0])
    got = back.metadata.get("provenance")
    if prov is None:
        return
    if not isinstance(got, Mapping) or dict(got) != dict(prov):
        raise ExportCheckError(f"{what} self-check failed: metadata.provenance read back is "
                               f"{got!r}, not {dict(prov)!r}; nothing written")  # fmt: skip


def _same_mass_data(a: Robot, b: Robot) -> bool:
    """Masses, centres of mass, payload, gravity and compliances exactly equal (or both absent)."""
    if a.masses is None or b.masses is None:
        return a.masses is None and b.masses is None
    pairs: list[tuple[Any, Any]] = [(a.masses, b.masses), (a.coms, b.coms),
             (a.payload_com, b.payload_com),
             (a.gravity, b.gravity), (a.joint_compliance, b.joint_compliance)]  # fmt: skip
    return a.payload_mass == b.payload_mass and all(np.array_equal(x, y) for x, y in pairs)


# -- the compliance table beside a URDF -------------------------------------------------------
def compliance_table_path(urdf_path: str | Path) -> Path:
    """Where the compliance table of a URDF export goes: ``NAME.compliance.yaml`` beside it."""
    p = Path(urdf_path)
    return p.with_name(p.stem + ".compliance.yaml")


def compliance_table(robot: Robot, *, provenance: Mapping[str, Any] | None = None) -> str:
    """The joint compliances and the mass data of a robot with masses, as YAML (SI units).

    A URDF cannot carry joint compliance (it has no element for it; its ``<inertial>`` masses
    are not this model's), so a URDF export of a robot with masses comes with this table: per
    joint ``c`` [rad/(N m) or m/N], the link mass [kg] and centre of mass in kincal's link
    frame [m], then the payload and the gravity vector in the base frame. The controller
    deflects joint ``i`` by ``c_i tau_i(q)`` (``kincal.compliance``); the URDF is the rigid
    geometry. The kincal model YAML/JSON exports carry all of it.

    Raises
    ------
    ValueError
        The robot has no masses (nothing to write).
    """
    if robot.masses is None or robot.coms is None:
        raise ValueError(f"robot {robot.name!r} has no masses: it has no compliance table")
    assert robot.joint_names is not None
    joints = []
    for i, name in enumerate(robot.joint_names):
        rev = robot.joint_types[i] == "revolute"
        joints.append({
            "joint": name, "type": robot.joint_types[i],
            "compliance": float(robot.joint_compliance[i]),
            "compliance_unit": "rad/(N m)" if rev else "m/N",
            "identified": bool(robot.identify_mask[robot.index(f"c{i + 1}")]),
            "link_mass_kg": float(robot.masses[i]),
            "link_com_m": [float(v) for v in robot.coms[i]],
        })  # fmt: skip
    data: dict[str, Any] = {
        "note": "URDF cannot carry joint compliance: the URDF beside this file is the rigid "
        "geometry; the loaded arm at commanded q is at q + c * tau(q), tau_i the gravity "
        "torque about joint i of the links beyond it and the payload, evaluated at q "
        "(kincal.compliance). COMs are in kincal's link frame i (paper eq. 8), not the URDF's.",
        "robot": robot.name,
        "joints": joints,
        "payload": {"mass_kg": robot.payload_mass,
                    "com_m": [float(v) for v in robot.payload_com]},
        "gravity_m_s2": [float(v) for v in robot.gravity],
    }  # fmt: skip
    if provenance is not None:
        data["provenance"] = dict(provenance)
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def _check_value(shown: str, value: float, decimals: int, where: str) -> None:
    try:
        v = float(shown)
    except ValueError:
        raise ExportCheckError(f"table self-check failed: {where} prints {shown!r}, not a "
                               "number; nothing written") from None  # fmt: skip
    if not abs(v - value) <= 0.5 * 10.0**-decimals * (1.0 + 1e-9) + 1e-12 * abs(value):
        raise ExportCheckError(f"table self-check failed: {where} prints {shown}, the model has "
                               f"{value:.{decimals + 3}f}; nothing written")  # fmt: skip


def _check_table(robot: Robot, text: str, mark_unidentified: bool) -> None:
    lines = text.splitlines()
    rows = [ln.split() for ln in lines if ln.strip() and not ln.startswith("#")][1:]
    if len(rows) != robot.n_joints or any(len(r) != 6 for r in rows):
        raise ExportCheckError(f"table self-check failed: {len(rows)} rows of parameters for "
                               f"{robot.n_joints} joints; nothing written")  # fmt: skip
    names = ("theta", "d", "a", "alpha", "beta")
    mask = robot.identify_mask
    for i, row in enumerate(rows):
        if row[0] != str(i + 1):
            raise ExportCheckError(f"table self-check failed: row {i + 1} is numbered "
                                   f"{row[0]!r}; nothing written")  # fmt: skip
        for j in range(5):
            where = f"{names[j]}{i + 1}"
            hidden = mark_unidentified and not mask[5 * i + j]
            if (row[j + 1] == "*") != hidden:
                raise ExportCheckError(f"table self-check failed: {where} prints {row[j + 1]!r} "
                                       "against the identify mask; nothing written")  # fmt: skip
            if not hidden:
                _check_value(row[j + 1], float(robot.links[i, j]) * _TABLE_SCALE[j],
                             _TABLE_DECIMALS[j], where)  # fmt: skip
    frames = {m.group(1): m for m in (_FRAME_RE.match(ln) for ln in lines) if m is not None}
    for label, frame in (("base", robot.base), ("tool", robot.tool)):
        m = frames.get(label)
        if m is None:
            raise ExportCheckError(f"table self-check failed: no {label} line; nothing written")
        cells = [c.strip() for c in (m.group(2) + "," + m.group(3)).split(",")]
        if len(cells) != 6:
            raise ExportCheckError(f"table self-check failed: the {label} line has "
                                   f"{len(cells)} numbers, not 6; nothing written")  # fmt: skip
        for k in range(6):
            value = float(frame[k]) * (1e3 if k < 3 else 180.0 / math.pi)
            _check_value(cells[k], value, 3 if k < 3 else 4, f"{label}[{k}]")


def check_export(
    robot: Robot,
    fmt: ExportFormat,
    text: str,
    *,
    provenance: Mapping[str, Any] | None = None,
    mark_unidentified: bool = True,
) -> None:
    """Read an export back and compare it with ``robot``; raise if they differ.

    * ``urdf``: the chain ``base_link`` -> ``tool`` walked straight from the XML
      (:func:`kincal.io.urdf.export.urdf_chain_poses`, not the code that wrote it);
    * ``yaml`` / ``json``: loaded through the model file reader; joints, limits and mask equal,
      ``metadata.provenance`` equal to ``provenance``;
    * ``table``: every printed cell within half a unit of its last printed decimal of the
      model's value (the table is rounded for people: 0.001 mm, 0.0001 deg), ``*`` exactly on
      the parameters outside the identify mask, base and tool lines likewise.

    The forward kinematics (``urdf``, ``yaml``, ``json``) are compared on the zero, lower and
    upper limit configurations and 64 seeded random joint values within the limits; a position
    or rotation-angle difference above :data:`EXPORT_CHECK_TOL` (1e-9 m / rad) fails. The
    kincal version and the calibration sha256 of ``provenance`` must appear in the text.

    Raises
    ------
    ExportCheckError
        The message says what differs; the caller writes nothing.
    """
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"fmt: expected one of {', '.join(EXPORT_FORMATS)}, got {fmt!r}")
    prov = dict(provenance) if provenance is not None else None
    if fmt == "urdf":
        check_urdf_export(robot, text)
    elif fmt == "table":
        _check_table(robot, text, mark_unidentified)
    else:
        _check_model_file(robot, fmt, text, prov)
    for key in ("kincal_version", "calibration_input_sha256"):
        v = None if prov is None else prov.get(key)
        if v is not None and str(v) not in text:
            raise ExportCheckError(f"{fmt} self-check failed: the provenance {key} {v} is not "
                                   "in the output; nothing written")  # fmt: skip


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
