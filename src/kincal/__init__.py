"""kincal: kinematic calibration of serial robot arms.

The public API, small and at the top (loaded on first use, so ``import kincal`` stays fast)::

    import kincal

    robot = kincal.robots.aria()                      # or kincal.load_robot("arm.yaml")
    T = kincal.forward_kinematics(robot, q)           # (N, 4, 4) [m]
    J = kincal.identification_jacobian(robot, q)      # (N, 6, P), paper eq. 13
    data = kincal.read_csv("measured.csv", robot)     # kincal.Dataset
    result = kincal.identify(robot, data, "ols")      # kincal.CalibrationResult
    kincal.save_robot(result.robot, "calibrated.yaml")

Everything else lives in the modules named in ``docs/`` (``kincal.kinematics``,
``kincal.observability``, ``kincal.fixture``, ...).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from kincal import robots
    from kincal._version import __version__
    from kincal.dataset import Dataset, read_csv
    from kincal.errors import InputError, KincalError
    from kincal.identification import CalibrationResult, identify
    from kincal.io.model_file import load_robot, save_robot
    from kincal.jacobian import identification_jacobian
    from kincal.kinematics import forward_kinematics
    from kincal.model import Robot

#: public name -> the module that defines it (``robots`` is that module itself)
_HOMES: dict[str, str] = {
    "__version__": "kincal._version",  # importlib.metadata: 15 ms, paid by who asks
    "CalibrationResult": "kincal.identification",
    "Dataset": "kincal.dataset",
    "InputError": "kincal.errors",
    "KincalError": "kincal.errors",
    "Robot": "kincal.model",
    "forward_kinematics": "kincal.kinematics",
    "identification_jacobian": "kincal.jacobian",
    "identify": "kincal.identification",
    "load_robot": "kincal.io.model_file",
    "read_csv": "kincal.dataset",
    "robots": "kincal.robots",
    "save_robot": "kincal.io.model_file",
}

__all__ = [
    "CalibrationResult",
    "Dataset",
    "InputError",
    "KincalError",
    "Robot",
    "__version__",
    "forward_kinematics",
    "identification_jacobian",
    "identify",
    "load_robot",
    "read_csv",
    "robots",
    "save_robot",
]


def __getattr__(name: str) -> Any:
    """Load a public name from its home module on first use (PEP 562)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'kincal' has no attribute {name!r}")
    module = importlib.import_module(home)
    value = module if home == f"kincal.{name}" else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})
