"""Built-in robot models (model files next to this module)."""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from kincal.io.model_file import load_robot, loads_robot
from kincal.model import Robot

__all__ = ["BUILTIN", "aria", "builtin", "resolve_robot"]

#: names of the built-in models
BUILTIN = ("aria",)


def builtin(name: str) -> Robot:
    """A built-in model by name (``"aria"``)."""
    key = name.lower()
    if key not in BUILTIN:
        raise ValueError(f"unknown built-in robot {name!r}; expected one of {', '.join(BUILTIN)}")
    text = resources.files(__package__).joinpath(f"{key}.yaml").read_text(encoding="utf-8")
    return loads_robot(text, file=f"<built-in {key}>")


def aria() -> Robot:
    """Nominal ARIA: paper Table 1, limits of eq. 2 (q3 lower bound -pi), the 24-parameter mask."""
    return builtin("aria")


def resolve_robot(spec: str | os.PathLike[str]) -> Robot:
    """A built-in name (``aria``) or the path of a model file."""
    if isinstance(spec, str) and spec.lower() in BUILTIN:
        return builtin(spec)
    return load_robot(Path(spec))
