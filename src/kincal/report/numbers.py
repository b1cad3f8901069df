"""Display units and JSON-safe numbers of the study report.

The study computes in SI; the report shows millimetres and degrees. Lengths are multiplied
by :data:`PER_METRE_MM` (``x * 1e3``, which is not always bit-identical to ``x / units.MM``),
angles go through ``np.degrees`` / ``math.degrees`` (bit-identical to ``x * (180 / pi)``).
NaN and inf become None in the document (JSON has neither).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any, SupportsFloat

import numpy as np
from numpy.typing import NDArray

from kincal.model import Robot

__all__ = [
    "PER_METRE_MM",
    "display",
    "finite",
    "finite_list",
    "parameter_unit",
    "plain",
    "to_display",
]

Array = NDArray[np.float64]
#: millimetres per metre
PER_METRE_MM = 1e3


def finite(x: SupportsFloat) -> float | None:
    """A JSON-safe float (NaN and inf become None)."""
    v = float(x)
    return v if math.isfinite(v) else None


def finite_list(a: Iterable[float]) -> list[float | None]:
    """:func:`finite` of each value."""
    return [finite(v) for v in a]


def to_display(x: Array, kind: str) -> Array:
    """Lengths [m] to mm (``kind="position"``), angles [rad] to deg (``"orientation"``)."""
    return x * PER_METRE_MM if kind == "position" else np.degrees(x)


def parameter_unit(robot: Robot, name: str) -> str:
    """``"mm"`` for a length parameter, ``"deg"`` for an angle; a compliance keeps its SI unit
    (``"rad/(N m)"`` or ``"m/N"``)."""
    unit = robot.parameter_unit(name)
    return {"m": "mm", "rad": "deg"}.get(unit, unit)


def display(robot: Robot, name: str, value: float) -> float | None:
    """A parameter's value [m or rad] in mm or deg, a compliance as it is (None when not
    finite)."""
    unit = robot.parameter_unit(name)
    if unit == "m":
        return finite(value * PER_METRE_MM)
    return finite(math.degrees(value) if unit == "rad" else value)


def plain(obj: Any) -> Any:
    """JSON-ready copy: tuples to lists, numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, np.generic):
        return plain(obj.item())
    if isinstance(obj, float):
        return finite(obj)
    return obj
