"""The kincal model file (YAML), documented in the README ("Model files").

Loaded with a safe loader whose float resolver also accepts ``1e-3`` (YAML 1.1, and so PyYAML,
reads that as a string). Every error names the key path (``links[2].d``) and the file.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from kincal._files import write_text
from kincal.errors import InputError
from kincal.model import LINK_PARAMETERS, Robot, identify_mask_from_spec

__all__ = [
    "dumps_robot",
    "load_robot",
    "loads_robot",
    "robot_from_dict",
    "robot_to_dict",
    "save_robot",
]

_FLOAT_RE = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Loader(yaml.SafeLoader):
    """SafeLoader that reads ``1e-3`` as a float."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_RE, list("-+0123456789."))


def _mapping_without_duplicates(loader: yaml.SafeLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)

_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
_LINK_LENGTHS = {"d": True, "a": True, "theta": False, "alpha": False, "beta": False}


class _Reader:
    def __init__(self, file: str | None) -> None:
        self.file = file

    def fail(self, key: str, msg: str) -> InputError:
        return InputError(msg, file=self.file, key=key)

    def mapping(self, obj: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(obj, Mapping):
            raise self.fail(key, f"expected a mapping, got {_show(obj)}")
        return obj

    def require(self, m: Mapping[str, Any], k: str, key: str) -> Any:
        if k not in m:
            raise self.fail(f"{key}{k}" if not key else f"{key}.{k}", "required key is missing")
        return m[k]

    def number(self, obj: Any, key: str) -> float:
        if isinstance(obj, bool) or not isinstance(obj, int | float):
            raise self.fail(key, f"expected a number, got {_show(obj)}")
        v = float(obj)
        if not math.isfinite(v):
            raise self.fail(key, f"expected a finite number, got {obj!r}")
        return v

    def vector(self, obj: Any, key: str, size: int) -> list[float]:
        if not isinstance(obj, list | tuple) or len(obj) != size:
            raise self.fail(key, f"expected a list of {size} numbers, got {_show(obj)}")
        return [self.number(v, f"{key}[{i}]") for i, v in enumerate(obj)]

    def choice(self, obj: Any, key: str, options: Mapping[str, Any] | tuple[str, ...]) -> str:
        if not isinstance(obj, str) or obj not in options:
            raise self.fail(key, f"expected one of {', '.join(options)}, got {_show(obj)}")
        return obj


def _show(obj: Any) -> str:
    if isinstance(obj, str):
        return repr(obj)
    if obj is None:
        return "nothing (null)"
    return f"{type(obj).__name__} {obj!r}"


def robot_from_dict(data: Any, *, file: str | None = None) -> Robot:
    """Build a :class:`Robot` from the parsed model file; errors name the key path."""
    r = _Reader(file)
    m = r.mapping(data, "(top level)")
    known = {"name", "convention", "angle_unit", "length_unit", "links", "identify", "base",
             "tool", "description", "metadata"}  # fmt: skip
    unknown = sorted(set(m) - known)
    if unknown:
        raise r.fail(unknown[0], f"unknown key; expected one of {', '.join(sorted(known))}")
    name = m.get("name", "robot")
    if not isinstance(name, str):
        raise r.fail("name", f"expected a string, got {_show(name)}")
    r.choice(r.require(m, "convention", ""), "convention", ("hayati",))
    ang = _ANGLE_UNITS[r.choice(r.require(m, "angle_unit", ""), "angle_unit", _ANGLE_UNITS)]
    lng = _LENGTH_UNITS[r.choice(r.require(m, "length_unit", ""), "length_unit", _LENGTH_UNITS)]
    links_raw = r.require(m, "links", "")
    if not isinstance(links_raw, list) or not links_raw:
        raise r.fail("links", f"expected a non-empty list of links, got {_show(links_raw)}")
    links = np.zeros((len(links_raw), 5))
    types: list[str] = []
    limits = np.zeros((len(links_raw), 2))
    names: list[str] = []
    link_keys = {*LINK_PARAMETERS, "type", "limits", "name"}
    for i, lk in enumerate(links_raw):
        key = f"links[{i}]"
        lm = r.mapping(lk, key)
        bad = sorted(set(lm) - link_keys)
        if bad:
            raise r.fail(f"{key}.{bad[0]}", f"unknown key; expected {', '.join(sorted(link_keys))}")
        for j, p in enumerate(LINK_PARAMETERS):
            if p == "beta" and p not in lm:
                continue  # beta defaults to 0 (DH)
            v = r.number(r.require(lm, p, key), f"{key}.{p}")
            links[i, j] = v * (lng if _LINK_LENGTHS[p] else ang)
        jt = r.choice(lm.get("type", "revolute"), f"{key}.type", ("revolute", "prismatic"))
        types.append(jt)
        lim = r.vector(r.require(lm, "limits", key), f"{key}.limits", 2)
        scale = ang if jt == "revolute" else lng
        if lim[0] > lim[1]:
            raise r.fail(f"{key}.limits", f"lower limit {lim[0]} > upper limit {lim[1]}")
        limits[i] = [lim[0] * scale, lim[1] * scale]
        nm = lm.get("name", f"joint{i + 1}")
        if not isinstance(nm, str):
            raise r.fail(f"{key}.name", f"expected a string, got {_show(nm)}")
        names.append(nm)
    if len(set(names)) != len(names):
        raise r.fail("links", f"joint names must be distinct, got {names}")
    frames = {}
    for fk in ("base", "tool"):
        if fk not in m or m[fk] is None:
            frames[fk] = np.zeros(6)
            continue
        fm = r.mapping(m[fk], fk)
        bad = sorted(set(fm) - {"xyz", "rpy"})
        if bad:
            raise r.fail(f"{fk}.{bad[0]}", "unknown key; expected xyz, rpy")
        xyz = r.vector(fm.get("xyz", [0, 0, 0]), f"{fk}.xyz", 3)
        rpy = r.vector(fm.get("rpy", [0, 0, 0]), f"{fk}.rpy", 3)
        frames[fk] = np.array([v * lng for v in xyz] + [v * ang for v in rpy])
    n = len(links_raw)
    probe = Robot(links=links, joint_types=tuple(types), limits=limits)  # type: ignore[arg-type]
    ident = m.get("identify", "default")
    if isinstance(ident, str):
        try:
            mask = identify_mask_from_spec(ident, probe)
        except ValueError as exc:
            raise r.fail("identify", f"expected a list of parameter names or 'default', got "
                         f"{_show(ident)} ({exc}; specs like default+base+tool-theta1 work too)"
                         ) from None  # fmt: skip
    else:
        if not isinstance(ident, list):
            raise r.fail(
                "identify", f"expected a list of parameter names or 'default', got {_show(ident)}"
            )
        mask = np.zeros(5 * n + 12, dtype=bool)
        allowed = probe.parameter_names
        for i, p in enumerate(ident):
            if not isinstance(p, str) or p not in allowed:
                raise r.fail(
                    f"identify[{i}]",
                    f"unknown parameter {_show(p)}; expected names like theta1, d1, a1, alpha1, "
                    f"beta1 .. {allowed[5 * n - 1]}, base_x .. base_rz, tool_x .. tool_rz",
                )
            mask[allowed.index(p)] = True
    meta = m.get("metadata", {}) or {}
    if not isinstance(meta, Mapping):
        raise r.fail("metadata", f"expected a mapping, got {_show(meta)}")
    meta = dict(meta)
    if "description" in m:
        meta["description"] = m["description"]
    return Robot(
        links=links, joint_types=tuple(types), limits=limits, base=frames["base"],  # type: ignore[arg-type]
        tool=frames["tool"], identify=mask, name=name, joint_names=tuple(names), metadata=meta,
    )  # fmt: skip


def robot_to_dict(robot: Robot, *, degrees: bool = False, mm: bool = False) -> dict[str, Any]:
    """The model-file mapping of a robot (exact floats in SI units by default)."""
    ang = 180.0 / math.pi if degrees else 1.0
    lng = 1e3 if mm else 1.0
    links = []
    assert robot.joint_names is not None
    for i in range(robot.n_joints):
        L = robot.links[i]
        entry: dict[str, Any] = {"name": robot.joint_names[i]}
        for j, p in enumerate(LINK_PARAMETERS):
            entry[p] = float(L[j]) * (lng if _LINK_LENGTHS[p] else ang)
        entry["type"] = robot.joint_types[i]
        s = ang if robot.joint_types[i] == "revolute" else lng
        entry["limits"] = [float(robot.limits[i, 0]) * s, float(robot.limits[i, 1]) * s]
        links.append(entry)
    out: dict[str, Any] = {
        "name": robot.name,
        "convention": "hayati",
        "angle_unit": "deg" if degrees else "rad",
        "length_unit": "mm" if mm else "m",
        "links": links,
        "identify": list(robot.identified_names),
        "base": {"xyz": [float(v) * lng for v in robot.base[:3]],
                 "rpy": [float(v) * ang for v in robot.base[3:]]},
        "tool": {"xyz": [float(v) * lng for v in robot.tool[:3]],
                 "rpy": [float(v) * ang for v in robot.tool[3:]]},
    }  # fmt: skip
    if robot.metadata:
        out["metadata"] = _plain(dict(robot.metadata))
    return out


def _plain(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    return obj


def _dump(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def save_robot(robot: Robot, path: str | os.PathLike[str], **kw: bool) -> None:
    """Write the robot as a model file, atomically (``degrees=``, ``mm=`` choose the units)."""
    write_text(path, _dump(robot_to_dict(robot, **kw)))


def dumps_robot(robot: Robot, **kw: bool) -> str:
    """The model file text of a robot."""
    return _dump(robot_to_dict(robot, **kw))


def loads_robot(text: str, *, file: str | None = None) -> Robot:
    """Parse model-file text."""
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        if line is None and isinstance(getattr(exc, "position", None), int):
            line = text.count("\n", 0, exc.position) + 1  # type: ignore[attr-defined]
        raise InputError(f"not valid YAML: {exc}", file=file, line=line) from None
    return robot_from_dict(data, file=file)


def load_robot(path: str | os.PathLike[str]) -> Robot:
    """Load a model file; errors name the file and the key path."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read model file: {exc.strerror}", file=str(p)) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc.reason} at byte {exc.start}", file=str(p)) from None
    return loads_robot(text, file=str(p))
