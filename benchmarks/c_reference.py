"""Build and load the C reference kernels of ``fk_reference.c`` and ``jacobian_reference.c``
(for bench_kinematics.py).

``load()`` compiles both files with ``gcc -O3 -march=native -ffast-math -fopenmp-simd`` (linking
glibc's libmvec for the vectorised sin/cos) into one temporary shared library, loads it with
ctypes and returns ``(kernels, message)``: the FK kernels by name, each called as
``fk(robot, q, out)``; ``kernels`` is None with the reason in ``message`` where no compiler
exists or the build fails. ``CC`` overrides the compiler. ``load_jacobian()`` returns the
Jacobian kernels and their measuring variants of the same library, each called as
``jac(robot, q, cols, out)`` (``cols`` as ``kincal.jacobian.parameter_columns``), or None.
"""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from kincal.model import Robot
from kincal.spatial import rot_x, rot_y, rot_z

SOURCE = Path(__file__).with_name("fk_reference.c")
JACOBIAN_SOURCE = Path(__file__).with_name("jacobian_reference.c")
FLAGS = ["-O3", "-march=native", "-ffast-math", "-fopenmp-simd", "-shared", "-fPIC"]
MAX_JOINTS = 16
MAX_COLUMNS = 64  # MAXC in jacobian_reference.c

#: the FK entry points: bench name -> C function (fk_lanes has the Jacobian's signature)
FK_KERNELS = {"scalar": "fk_scalar", "vectorised": "fk_vectorised"}
#: the Jacobian entry points and measuring variants (jacobian_reference.c's header)
JACOBIAN_KERNELS = {
    "lanes": "jac_lanes",
    "lanes_nt": "jac_lanes_nt",
    "nostore": "jac_nostore",
    "frames": "jac_frames",
    "fill": "fill_lanes",
    "fill_nt": "fill_lanes_nt",
    "fk_lanes": "fk_lanes",
}

_PTR = ctypes.POINTER(ctypes.c_double)
_IPTR = ctypes.POINTER(ctypes.c_int)
_KEEP: list[object] = []  # the temporary folders and libraries live as long as the process
_BUILT: list[tuple[ctypes.CDLL | None, str]] = []

FK = Callable[[Robot, np.ndarray, np.ndarray], None]
Jacobian = Callable[[Robot, np.ndarray, np.ndarray, np.ndarray], None]


def _build() -> tuple[ctypes.CDLL | None, str]:
    """The shared library (built once per process) and the build command, or None and why."""
    if _BUILT:
        return _BUILT[0]
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        _BUILT.append(
            (None, "no C compiler (gcc or cc) on PATH: the C reference kernel is skipped")
        )
        return _BUILT[0]
    tmp = tempfile.TemporaryDirectory(prefix="kincal-cref-")
    _KEEP.append(tmp)
    lib_path = Path(tmp.name) / "libkincal_reference.so"
    cmd = [cc, *FLAGS, "-o", str(lib_path), str(SOURCE), str(JACOBIAN_SOURCE), "-lmvec", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        # without glibc's libmvec the vectorised variant falls back to scalar sin/cos
        cmd = [c for c in cmd if c != "-lmvec"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        msg = f"C reference kernel build failed ({' '.join(cmd)}): {proc.stderr.strip()}"
        _BUILT.append((None, msg))
        return _BUILT[0]
    lib = ctypes.CDLL(str(lib_path))
    _KEEP.append(lib)
    sources = (str(SOURCE), str(JACOBIAN_SOURCE))
    _BUILT.append((lib, " ".join(Path(c).name if c in sources else c for c in cmd)))
    return _BUILT[0]


def load() -> tuple[dict[str, FK] | None, str]:
    """``({"scalar": fk, "vectorised": fk, "lanes": fk}, command)`` or ``(None, reason)``."""
    lib, message = _build()
    if lib is None:
        return None, message
    kernels: dict[str, FK] = {}
    for name, symbol in FK_KERNELS.items():
        fn = getattr(lib, symbol)
        fn.restype = None
        fn.argtypes = [ctypes.c_long, ctypes.c_int, *([_PTR] * 5), _IPTR, _PTR, _PTR, _PTR]
        kernels[name] = _wrap_fk(fn)
    lanes = _jacobian_function(lib, JACOBIAN_KERNELS["fk_lanes"])
    kernels["lanes"] = lambda robot, q, out: lanes(robot, q, _NO_COLUMNS, out)
    return kernels, message


def load_jacobian() -> dict[str, Jacobian] | None:
    """The Jacobian kernels by name (``JACOBIAN_KERNELS``), or None when the build failed."""
    lib, _ = _build()
    if lib is None:
        return None
    return {name: _jacobian_function(lib, symbol) for name, symbol in JACOBIAN_KERNELS.items()}


_NO_COLUMNS = np.zeros(0, dtype=np.int64)


def _constants(robot: Robot) -> tuple[tuple[np.ndarray, ...], tuple[object, ...]]:
    """The chain's constant arrays (theta, d, a, Kr, rev, Tb, Tt) and their ctypes pointers."""
    L = robot.links
    if robot.n_joints > MAX_JOINTS:
        raise ValueError(f"the C reference kernel takes at most {MAX_JOINTS} joints")
    arrays = (
        np.ascontiguousarray(L[:, 0]), np.ascontiguousarray(L[:, 1]),
        np.ascontiguousarray(L[:, 2]),
        np.ascontiguousarray(rot_x(L[:, 3]) @ rot_y(L[:, 4])),
        np.ascontiguousarray(robot.revolute, dtype=np.intc),
        np.ascontiguousarray(robot.T_base_0), np.ascontiguousarray(robot.T_n_tool),
    )  # fmt: skip
    ptrs = tuple(x.ctypes.data_as(_IPTR if x.dtype == np.intc else _PTR) for x in arrays)
    return arrays, ptrs


def _check(robot: Robot, q: np.ndarray, out: np.ndarray, shape: tuple[int, ...]) -> None:
    if q.dtype != np.float64 or not q.flags.c_contiguous or q.shape[1] != robot.n_joints:
        raise ValueError("q: expected a C-contiguous float64 (N, n) array")
    if out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out: expected a C-contiguous float64 {shape} array")


def _wrap_fk(fn: ctypes._CFuncPtr) -> FK:
    cache: dict[int, tuple[object, ...]] = {}

    def fk(robot: Robot, q: np.ndarray, out: np.ndarray) -> None:
        """``out[k] = T_base_tool(q[k])``; q (N, n) and out (N, 4, 4) C-contiguous float64."""
        key = id(robot)
        if key not in cache:
            cache[key] = (robot, *_constants(robot))
        ptrs = cache[key][2]
        _check(robot, q, out, (q.shape[0], 4, 4))
        fn(q.shape[0], robot.n_joints, q.ctypes.data_as(_PTR), *ptrs, out.ctypes.data_as(_PTR))

    return fk


def _axes_rpy(rpy: np.ndarray) -> np.ndarray:
    """The axes of ``Rz(rz) Ry(ry) Rx(rx)``'s three rotations, rows: Rz Ry e_x, Rz e_y, e_z."""
    Rz, Ry = rot_z(float(rpy[2])), rot_y(float(rpy[1]))
    return np.array([Rz @ Ry @ [1.0, 0.0, 0.0], Rz @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


_TRANS, _ROT, _PURE = (0.0, 1.0, 0.0), (1.0, 0.0, 1.0), (0.0, 0.0, 1.0)


def jacobian_plan(robot: Robot, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The C kernel's column plan ``(pf, po, pw)`` of the parameter columns ``cols``.

    Column j moves the tool by ``v = wa (u x (p_tool - o)) + wb u``, ``w = wc u`` with the axis
    ``u = R_f c`` (``pw[j, :3] = c``, ``pf[j] = f``), ``o`` the origin of frame ``po[j]`` and
    ``pw[j, 3:] = (wa, wb, wc)``: (1, 0, 1) a rotation about the line along u through o,
    (0, 1, 0) a translation along u, (0, 0, 1) a rotation of the tool frame about its own
    origin. Frame 0 is ``T_base_0``, frame i that times ``A_1 ... A_i``. theta_i, d_i: z of frame
    i - 1; a_i, alpha_i: the x axis of frame i before its ``Ry(beta_i)``, ``cos(beta) x +
    sin(beta) z``; beta_i: y of frame i (paper eq. 8-9); base: the world axes, the base rpy
    rotations about the base origin; tool: the flange axes, the tool rpy axes in the flange.
    """
    n = robot.n_joints
    nc = len(cols)
    if nc > MAX_COLUMNS:
        raise ValueError(f"the C reference kernel takes at most {MAX_COLUMNS} columns")
    pf = np.zeros(nc, dtype=np.intc)
    po = np.zeros(nc, dtype=np.intc)
    pw = np.zeros((nc, 6))
    R0 = robot.T_base_0[:3, :3]
    base_axes = _axes_rpy(np.asarray(robot.base[3:]))
    tool_axes = _axes_rpy(np.asarray(robot.tool[3:]))
    for j, col in enumerate(int(c) for c in cols):
        if col < 5 * n:
            i, kind_of = divmod(col, 5)  # link i + 1 in the paper's numbering
            beta = float(robot.links[i, 4])
            if kind_of <= 1:  # theta: about z of frame i, through its origin; d: along it
                f, o, c, w = i, i, (0.0, 0.0, 1.0), _ROT if kind_of == 0 else _TRANS
            elif kind_of <= 3:  # a: along x before Ry(beta); alpha: about it through o_{i+1}
                f, o, c = i + 1, i + 1, (math.cos(beta), 0.0, math.sin(beta))
                w = _TRANS if kind_of == 2 else _ROT
            else:  # beta: about y of frame i + 1 through its origin
                f, o, c, w = i + 1, i + 1, (0.0, 1.0, 0.0), _ROT
        elif col < 5 * n + 6:  # base: world axes written on frame 0's axes (c = R0^T u)
            k = col - 5 * n
            u = np.eye(3)[k] if k < 3 else base_axes[k - 3]
            f, o, c, w = 0, 0, tuple(R0.T @ u), _TRANS if k < 3 else _ROT
        elif col < 5 * n + 9:  # tool translations: the flange axes
            f, o, c, w = n, n, tuple(np.eye(3)[col - 5 * n - 6]), _TRANS
        elif col < 5 * n + 12:  # tool rotations: the tool rpy axes in the flange frame
            f, o, c, w = n, n, tuple(tool_axes[col - 5 * n - 9]), _PURE
        else:
            raise ValueError(f"column {col}: the C reference kernel has no compliance columns")
        pf[j], po[j] = f, o
        pw[j, :3], pw[j, 3:] = c, w
    return pf, po, np.ascontiguousarray(pw)


def _jacobian_function(lib: ctypes.CDLL, symbol: str) -> Jacobian:
    fn = getattr(lib, symbol)
    fn.restype = None
    fn.argtypes = [ctypes.c_long, ctypes.c_int, *([_PTR] * 5), _IPTR, _PTR, _PTR,
                   ctypes.c_int, _IPTR, _IPTR, _PTR, _PTR]  # fmt: skip
    cache: dict[tuple[int, bytes], tuple[object, ...]] = {}
    fk = symbol == "fk_lanes"

    def jac(robot: Robot, q: np.ndarray, cols: np.ndarray, out: np.ndarray) -> None:
        """``out[k]`` (6, len(cols)) = the Jacobian columns ``cols`` at ``q[k]``; fk_lanes:
        ``out[k]`` (4, 4) = the tool pose (``cols`` ignored)."""
        key = (id(robot), np.asarray(cols, dtype=np.int64).tobytes())
        if key not in cache:
            plan = jacobian_plan(robot, np.zeros(0, dtype=np.int64) if fk else cols)
            pptrs = tuple(x.ctypes.data_as(_IPTR if x.dtype == np.intc else _PTR) for x in plan)
            cache[key] = (robot, *_constants(robot), plan, pptrs)
        ptrs, pptrs = cache[key][2], cache[key][4]
        nc = 0 if fk else len(cols)
        _check(robot, q, out, (q.shape[0], 4, 4) if fk else (q.shape[0], 6, nc))
        fn(q.shape[0], robot.n_joints, q.ctypes.data_as(_PTR), *ptrs, nc, *pptrs,
           out.ctypes.data_as(_PTR))  # fmt: skip

    return jac
