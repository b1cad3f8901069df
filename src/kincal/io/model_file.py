"""The kincal model file (YAML), documented in the README ("Model files").

Read with a PyYAML ``SafeLoader`` whose implicit resolvers are the YAML 1.2 core schema
(``1e-3`` is a float, ``2024-05-01`` and ``1:30`` are strings, only ``true``/``false`` are
booleans), plus a check that refuses the plain scalars YAML 1.1 tools read differently
(``0410``, ``0x1A``, ``0o17``, ``1_000``, ``1:30``, ``yes``/``on``/...): a model file must mean
the same thing to every reader. Aliases, tags other than the core ones, non-string keys,
duplicate keys, nesting deeper than :data:`MAX_DEPTH` and files larger than
:data:`MAX_FILE_BYTES` are refused. Every error names the file and the key path
(``links[2].d``) or the line.
"""

from __future__ import annotations

import hashlib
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
    "MAX_DEPTH",
    "MAX_FILE_BYTES",
    "dumps_robot",
    "load_robot",
    "loads_robot",
    "model_sha256",
    "robot_from_dict",
    "robot_to_dict",
    "save_robot",
]

#: Largest model file read [bytes] (ARIA's is about 2 kB).
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of lists and mappings (a model file needs 4; ``metadata`` gets the rest).
MAX_DEPTH = 32

_YAML = "tag:yaml.org,2002:"
_STR, _INT, _FLOAT, _BOOL, _NULL = (_YAML + t for t in ("str", "int", "float", "bool", "null"))
_SEQ, _MAP = _YAML + "seq", _YAML + "map"
_AMBIGUOUS = "tag:kincal,2024:ambiguous"  # never constructed: refused with its key path

# YAML 1.2 core schema (https://yaml.org/spec/1.2.2/#1032-tag-resolution), decimal only
_CORE = {
    _NULL: re.compile(r"^(?:~|null|Null|NULL|)$"),
    _BOOL: re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
    _INT: re.compile(r"^[-+]?(?:0|[1-9][0-9]*)$"),
    _FLOAT: re.compile(
        r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
    ),
}
# plain scalars that YAML 1.1 (PyYAML's SafeLoader, many other tools) reads differently
_AMBIGUOUS_FORMS = (
    (re.compile(r"^[-+]?0[0-9_]+$"), "has a leading zero (YAML 1.1 reads 0410 as octal 264)"),
    (re.compile(r"^[-+]?0[xXoObB][0-9a-fA-F_]*$"), "is hex, octal or binary"),
    (re.compile(r"^[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?$"),
     "is base 60 in YAML 1.1 (1:30 reads as 90)"),
    (re.compile(r"^(?=[^_]*_)[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)?$"),
     "has underscores (YAML 1.1 reads 1_000 as 1000)"),
    (re.compile(r"^(?:yes|Yes|YES|no|No|NO|on|On|ON|off|Off|OFF|y|Y|n|N)$"),
     "is a boolean in YAML 1.1"),
)  # fmt: skip


class _Loader(yaml.SafeLoader):
    """SafeLoader with the YAML 1.2 core schema, no aliases and a bounded depth."""

    def __init__(self, stream: str, file: str | None) -> None:
        super().__init__(stream)
        self.file = file
        self.depth = 0

    def fetch_flow_collection_start(self, TokenClass: Any) -> None:
        # refused while scanning: the scanner's simple-key search is quadratic in flow depth
        if self.flow_level >= MAX_DEPTH:
            raise InputError(
                f"lists and mappings nested deeper than {MAX_DEPTH} levels",
                file=self.file, line=self.line + 1,
            )  # fmt: skip
        super().fetch_flow_collection_start(TokenClass)

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]
        if self.check_event(yaml.AliasEvent):
            raise InputError(
                "aliases (*name) are not allowed in a model file; write the value out",
                file=self.file, line=mark.line + 1,
            )  # fmt: skip
        if self.depth >= MAX_DEPTH and not self.check_event(yaml.ScalarEvent):
            raise InputError(
                f"lists and mappings nested deeper than {MAX_DEPTH} levels",
                file=self.file, line=mark.line + 1,
            )  # fmt: skip
        self.depth += 1
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


_Loader.yaml_implicit_resolvers = {}  # none of SafeLoader's YAML 1.1 resolvers
# the ambiguous forms first (the core float pattern also matches 0410), then the core schema
for _regexp, _ in _AMBIGUOUS_FORMS:
    _Loader.add_implicit_resolver(_AMBIGUOUS, _regexp, list("-+0123456789.yYnNoO"))
_FIRST = {_NULL: ["~", "n", "N", ""], _BOOL: list("tTfF")}
for _tag, _regexp in _CORE.items():
    _Loader.add_implicit_resolver(_tag, _regexp, _FIRST.get(_tag, list("-+0123456789.")))


class _Dumper(yaml.SafeDumper):
    """SafeDumper that also quotes every string the model-file loader would not read as one."""


for _tag, _regexp in _CORE.items():
    _Dumper.add_implicit_resolver(_tag, _regexp, None)
for _regexp, _ in _AMBIGUOUS_FORMS:
    _Dumper.add_implicit_resolver(_AMBIGUOUS, _regexp, None)


def _short_tag(tag: str) -> str:
    return "!!" + tag[len(_YAML) :] if tag.startswith(_YAML) else tag


def _tag_not_allowed(tag: str) -> str:
    return (
        f"not valid YAML for a model file: the tag {_short_tag(tag)!r} is not allowed (only "
        "strings, numbers, true/false, null, lists and mappings)"
    )


def _check_nodes(root: yaml.Node, file: str | None) -> None:
    """Refuse what a model file must not hold, naming the key path and line.

    Keys must be strings (a plain ``on:`` key is the string ``"on"``), unique, and every
    scalar must have one meaning in YAML 1.1 and 1.2; tags other than the core ones are refused.
    """

    def fail(node: yaml.Node, key: str, msg: str) -> InputError:
        return InputError(msg, file=file, line=node.start_mark.line + 1, key=key or None)

    stack: list[tuple[yaml.Node, str]] = [(root, "")]
    while stack:
        node, key = stack.pop()
        where = key or "(top level)"
        if isinstance(node, yaml.ScalarNode):
            if node.tag == _AMBIGUOUS:
                why = next(w for r, w in _AMBIGUOUS_FORMS if r.match(node.value))
                raise fail(
                    node, where,
                    f"{node.value!r} {why}; write a decimal number (410, 0.41, 1.5e-3) or "
                    f"true/false, or quote it ('{node.value}') if it is text",
                )  # fmt: skip
            if node.tag in _CORE and not _CORE[node.tag].match(node.value):
                raise fail(
                    node, where,
                    f"{_short_tag(node.tag)} {node.value!r} is not in the YAML 1.2 core form "
                    "(decimal numbers, true/false, null)",
                )  # fmt: skip
            if node.tag != _STR and node.tag not in _CORE:
                raise fail(node, where, _tag_not_allowed(node.tag))
        elif isinstance(node, yaml.SequenceNode):
            if node.tag != _SEQ:
                raise fail(node, where, _tag_not_allowed(node.tag))
            stack.extend((v, f"{key}[{i}]") for i, v in reversed(list(enumerate(node.value))))
        elif isinstance(node, yaml.MappingNode):
            if node.tag != _MAP:
                raise fail(node, where, _tag_not_allowed(node.tag))
            seen: dict[str, int] = {}
            children = []
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag == _AMBIGUOUS:
                    k.tag = _STR  # a plain `on:` or `yes:` key is the string, never a boolean
                if not (isinstance(k, yaml.ScalarNode) and k.tag == _STR):
                    shown = f"{_short_tag(k.tag)} {k.value!r}"
                    if not isinstance(k, yaml.ScalarNode):
                        shown = "a list" if isinstance(k, yaml.SequenceNode) else "a mapping"
                    raise fail(k, where, f"keys must be strings; got {shown} (quote the key)")
                line = k.start_mark.line + 1
                if k.value in seen:
                    raise fail(
                        k, where,
                        f"duplicate key {k.value!r} (first on line {seen[k.value]})",
                    )  # fmt: skip
                seen[k.value] = line
                children.append((v, f"{key}.{k.value}" if key else k.value))
            stack.extend(reversed(children))


def _parse_yaml(text: str, file: str | None) -> Any:
    """The data of a model file's text; every problem an InputError with line or key path."""
    if len(text) > MAX_FILE_BYTES:
        raise InputError(f"larger than the {MAX_FILE_BYTES} bytes a model file may hold", file=file)
    loader = None
    try:
        loader = _Loader(text, file)  # refuses non-printable characters (ReaderError)
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node, file)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        if line is None and isinstance(getattr(exc, "position", None), int):
            line = text.count("\n", 0, exc.position) + 1  # type: ignore[attr-defined]
        raise InputError(f"not valid YAML: {exc}", file=file, line=line) from None
    finally:
        if loader is not None:
            loader.dispose()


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
        return _clip(repr(obj))
    if obj is None:
        return "nothing (null)"
    return f"{type(obj).__name__} {_clip(repr(obj))}"


def _clip(text: str, size: int = 80) -> str:
    return text if len(text) <= size else text[: size - 3] + "..."


def _check_turn(r: _Reader, value: float, unit: float, key: str) -> None:
    """An angle parameter (theta, alpha, beta, an rpy angle) of more than a full turn is never
    needed: most likely degrees under ``angle_unit: rad``."""
    if abs(value * unit) > 2.0 * math.pi * (1.0 + 1e-9):
        name = "rad" if unit == 1.0 else "deg"
        hint = " (degrees given as radians? write angle_unit: deg)" if name == "rad" else ""
        raise r.fail(key, f"{value:.6g} {name} is more than a full turn{hint}")


def robot_from_dict(data: Any, *, file: str | None = None) -> Robot:
    """Build a :class:`Robot` from the parsed model file; errors name the key path."""
    r = _Reader(file)
    m = r.mapping(data, "(top level)")
    known = {"name", "convention", "angle_unit", "length_unit", "links", "identify", "base",
             "tool", "description", "metadata", "payload", "gravity"}  # fmt: skip
    unknown = sorted(set(m) - known, key=str)
    if unknown:
        raise r.fail(str(unknown[0]), f"unknown key; expected one of {', '.join(sorted(known))}")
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
    link_keys = {*LINK_PARAMETERS, "type", "limits", "name", *_MASS_KEYS}
    mass_rows: list[tuple[float | None, list[float], float]] = []
    for i, lk in enumerate(links_raw):
        key = f"links[{i}]"
        lm = r.mapping(lk, key)
        bad = sorted(set(lm) - link_keys, key=str)
        if bad:
            raise r.fail(f"{key}.{bad[0]}", f"unknown key; expected {', '.join(sorted(link_keys))}")
        for j, p in enumerate(LINK_PARAMETERS):
            if p == "beta" and p not in lm:
                continue  # beta defaults to 0 (DH)
            v = r.number(r.require(lm, p, key), f"{key}.{p}")
            if not _LINK_LENGTHS[p]:
                _check_turn(r, v, ang, f"{key}.{p}")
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
        mass_rows.append(_link_mass(r, lm, key, lng))
    if len(set(names)) != len(names):
        raise r.fail("links", f"joint names must be distinct, got {names}")
    frames = {}
    for fk in ("base", "tool"):
        if fk not in m or m[fk] is None:
            frames[fk] = np.zeros(6)
            continue
        fm = r.mapping(m[fk], fk)
        bad = sorted(set(fm) - {"xyz", "rpy"}, key=str)
        if bad:
            raise r.fail(f"{fk}.{bad[0]}", "unknown key; expected xyz, rpy")
        xyz = r.vector(fm.get("xyz", [0, 0, 0]), f"{fk}.xyz", 3)
        rpy = r.vector(fm.get("rpy", [0, 0, 0]), f"{fk}.rpy", 3)
        for k, v in enumerate(rpy):
            _check_turn(r, v, ang, f"{fk}.rpy[{k}]")
        frames[fk] = np.array([v * lng for v in xyz] + [v * ang for v in rpy])
    n = len(links_raw)
    masses = _masses(r, m, mass_rows, lng)
    probe = Robot(links=links, joint_types=tuple(types), limits=limits, **masses)  # type: ignore[arg-type]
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
        if not ident:
            raise r.fail(
                "identify",
                "an empty list identifies nothing; name the parameters or write 'default'",
            )
        mask = np.zeros(probe.n_parameters, dtype=bool)
        allowed = probe.parameter_names
        for i, p in enumerate(ident):
            if not isinstance(p, str) or p not in allowed:
                raise r.fail(
                    f"identify[{i}]",
                    f"unknown parameter {_show(p)}; expected names like theta1, d1, a1, alpha1, "
                    f"beta1 .. {allowed[5 * n - 1]}, base_x .. base_rz, tool_x .. tool_rz"
                    + (f", c1 .. c{n}" if probe.has_masses else ""),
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
        **masses,
    )  # fmt: skip


#: optional per-link keys of a robot with masses (all SI except ``com``, in ``length_unit``)
_MASS_KEYS = ("mass", "com", "compliance")


def _link_mass(
    r: _Reader, lm: Mapping[str, Any], key: str, lng: float
) -> tuple[float | None, list[float], float]:
    """A link's ``mass`` [kg] (None: absent), ``com`` [length_unit] and ``compliance`` [SI]."""
    if "mass" not in lm:
        for k in ("com", "compliance"):
            if k in lm:
                raise r.fail(f"{key}.{k}", "needs the link's mass (key 'mass', kg)")
        return None, [0.0, 0.0, 0.0], 0.0
    mass = r.number(lm["mass"], f"{key}.mass")
    if mass < 0:
        raise r.fail(f"{key}.mass", f"expected a mass >= 0 [kg], got {mass!r}")
    com = [v * lng for v in r.vector(lm.get("com", [0, 0, 0]), f"{key}.com", 3)]
    c = r.number(lm.get("compliance", 0.0), f"{key}.compliance")
    return mass, com, c


def _masses(
    r: _Reader,
    m: Mapping[str, Any],
    rows: list[tuple[float | None, list[float], float]],
    lng: float,
) -> dict[str, Any]:
    """The Robot keywords of the mass distribution: every link has a mass, or none does."""
    given = [row[0] is not None for row in rows]
    if not any(given):
        if m.get("payload") is not None:
            raise r.fail("payload", "needs the links' masses (key 'mass' on every link)")
        out: dict[str, Any] = {}
        if m.get("gravity") is not None:
            out["gravity"] = np.array(r.vector(m["gravity"], "gravity", 3))
        return out
    if not all(given):
        i = given.index(False)
        raise r.fail(f"links[{i}].mass", "required key is missing (every link has a mass, "
                     "or none does)")  # fmt: skip
    out = {
        "masses": np.array([row[0] for row in rows], dtype=np.float64),
        "coms": np.array([row[1] for row in rows], dtype=np.float64),
        "compliance": np.array([row[2] for row in rows], dtype=np.float64),
    }
    if m.get("gravity") is not None:
        out["gravity"] = np.array(r.vector(m["gravity"], "gravity", 3))
    if m.get("payload") is not None:
        pm = r.mapping(m["payload"], "payload")
        bad = sorted(set(pm) - {"mass", "com"}, key=str)
        if bad:
            raise r.fail(f"payload.{bad[0]}", "unknown key; expected mass, com")
        mass = r.number(r.require(pm, "mass", "payload"), "payload.mass")
        if mass < 0:
            raise r.fail("payload.mass", f"expected a mass >= 0 [kg], got {mass!r}")
        out["payload_mass"] = mass
        out["payload_com"] = np.array(
            [v * lng for v in r.vector(pm.get("com", [0, 0, 0]), "payload.com", 3)]
        )
    return out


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
        if robot.masses is not None and robot.coms is not None:
            entry["mass"] = float(robot.masses[i])
            entry["com"] = [float(v) * lng for v in robot.coms[i]]
            entry["compliance"] = float(robot.joint_compliance[i])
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
    if robot.has_masses:
        out["payload"] = {"mass": robot.payload_mass,
                          "com": [float(v) * lng for v in robot.payload_com]}  # fmt: skip
        out["gravity"] = [float(v) for v in robot.gravity]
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
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=100)


def save_robot(robot: Robot, path: str | os.PathLike[str], **kw: bool) -> None:
    """Write the robot as a model file, atomically (``degrees=``, ``mm=`` choose the units)."""
    write_text(path, _dump(robot_to_dict(robot, **kw)))


def dumps_robot(robot: Robot, **kw: bool) -> str:
    """The model file text of a robot."""
    return _dump(robot_to_dict(robot, **kw))


def model_sha256(robot: Robot) -> str:
    """The sha256 (hex) of a robot's model file text (:func:`dumps_robot`): the model as used,
    recorded in the files kincal writes (``robot_record``, the dataset CSV's robot line)."""
    return hashlib.sha256(dumps_robot(robot).encode("utf-8")).hexdigest()


def loads_robot(text: str, *, file: str | None = None) -> Robot:
    """Parse model-file text."""
    return robot_from_dict(_parse_yaml(text, file), file=file)


def load_robot(path: str | os.PathLike[str]) -> Robot:
    """Load a model file; errors name the file and the key path."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise InputError(f"cannot read model file: {exc.strerror}", file=str(p)) from None
    if len(raw) > MAX_FILE_BYTES:
        raise InputError(
            f"larger than the {MAX_FILE_BYTES} bytes a model file may hold", file=str(p)
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text: {exc.reason} at byte {exc.start}", file=str(p)) from None
    if "<robot" in text[:20000] and text.lstrip().startswith("<"):
        raise InputError(
            "is a URDF (XML), not a kincal model file; convert the chain first: kincal import "
            f"urdf {p} --base LINK --tip LINK --out MODEL.yaml, then pass MODEL.yaml",
            file=str(p),
        )
    return loads_robot(text, file=str(p))
