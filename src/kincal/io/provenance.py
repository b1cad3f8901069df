"""Provenance of every export: kincal version, source model, calibration input sha256, date.

Read from the arguments, else from the robot's metadata (``source_model``,
``calibration_input_sha256``, directly or under ``provenance``; the sha256 also from
``calibration.input_sha256``, where ``kincal calibrate`` records it in ``model.yaml``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

from kincal._version import __version__
from kincal.model import Robot

__all__ = ["EDIT_TOLERANCE", "edit_summary", "edits_since_calibration", "provenance_record"]

_SHA256_RE = re.compile(r"^[0-9a-f]{64}$")


#: where else in the metadata a provenance value may be: (mapping, key) pairs
_ALIASES: dict[str, tuple[tuple[str, str], ...]] = {
    "calibration_input_sha256": (("calibration", "input_sha256"),),
}


def _metadata_value(robot: Robot | None, key: str) -> Any:
    """``key`` from the robot's metadata (any mapping: it is read-only on a Robot)."""
    if robot is None:
        return None
    meta = robot.metadata
    if meta.get(key) is not None:
        return meta[key]
    places = (("provenance", key), *_ALIASES.get(key, ()))
    for outer, inner in places:
        sub = meta.get(outer)
        if isinstance(sub, Mapping) and sub.get(inner) is not None:
            return sub[inner]
    return None


#: a parameter that moved by more than this [m, rad] from the value ``kincal calibrate``
#: recorded was edited: far above a model file's round trip (bit for bit in SI, 1e-12 in mm/deg),
#: far below any deliberate change
EDIT_TOLERANCE = 1e-10


def edits_since_calibration(robot: Robot) -> tuple[str, ...]:
    """The parameters whose value differs from the one ``kincal calibrate`` recorded in the
    model's ``metadata.calibration.parameters`` (``name: recorded -> now``, SI), or () when
    they all agree or nothing is recorded (a model made by hand, or by an older kincal).

    A model edited after calibration still carries the calibration's provenance; exporting it
    would put that provenance on parameters the calibration did not produce.
    """
    cal = robot.metadata.get("calibration")
    recorded = cal.get("parameters") if isinstance(cal, Mapping) else None
    if not isinstance(recorded, Mapping):
        return ()
    now = dict(zip(robot.parameter_names, robot.parameters.tolist(), strict=True))
    edits = []
    for name, value in recorded.items():
        if name not in now:
            edits.append(f"{name}: recorded, no longer in the model")
        elif not isinstance(value, int | float) or abs(float(value) - now[name]) > EDIT_TOLERANCE:
            edits.append(f"{name}: {value!r} -> {now[name]!r}")
    return tuple(edits)


def edit_summary(edits: Sequence[str], most: int = 5) -> str:
    """The first ``most`` of :func:`edits_since_calibration`'s entries for a message."""
    shown = "; ".join(edits[:most])
    return shown + (f"; and {len(edits) - most} more" if len(edits) > most else "")


def provenance_record(
    robot: Robot | None = None,
    *,
    source: str | None = None,
    calibration_sha256: str | None = None,
    date: datetime | str | None = None,
) -> dict[str, str | None]:
    """The provenance written with every export.

    Parameters
    ----------
    robot : Robot, optional
        Missing values are taken from its metadata (``source_model``,
        ``calibration_input_sha256``, directly or under ``provenance``; the sha256 also from
        ``calibration.input_sha256``, as ``kincal calibrate`` writes it).
    source : str, optional
        The source model (file path or built-in name).
    calibration_sha256 : str, optional
        sha256 (64 hex digits) of the calibration input file.
    date : datetime or str, optional
        Default now; a datetime is written in UTC as ``YYYY-MM-DDTHH:MM:SSZ``.

    Returns
    -------
    dict
        ``kincal_version``, ``source_model``, ``calibration_input_sha256``, ``date``.
    """
    src = source if source is not None else _metadata_value(robot, "source_model")
    sha = calibration_sha256
    if sha is None:
        sha = _metadata_value(robot, "calibration_input_sha256")
    if sha is not None:
        sha = str(sha).lower()
        if not _SHA256_RE.match(sha):
            raise ValueError(f"calibration_sha256: expected 64 hex digits, got {sha!r}")
    if date is None:
        date = datetime.now(UTC)
    if isinstance(date, datetime):
        if date.tzinfo is None:
            raise ValueError("date: expected a timezone-aware datetime (UTC)")
        date = date.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return {
        "kincal_version": __version__,
        "source_model": None if src is None else str(src),
        "calibration_input_sha256": sha,
        "date": str(date),
    }
