"""Build and load the C reference FK kernels of ``fk_reference.c`` (for bench_kinematics.py).

``load()`` compiles ``fk_reference.c`` with ``gcc -O3 -march=native -ffast-math -fopenmp-simd``
(linking glibc's libmvec for the vectorised sin/cos) into a temporary shared library, loads it
with ctypes and returns ``(kernels, message)``; ``kernels`` is None with the reason in
``message`` where no compiler exists or the build fails. ``CC`` overrides the compiler.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from kincal.model import Robot
from kincal.spatial import rot_x, rot_y

SOURCE = Path(__file__).with_name("fk_reference.c")
FLAGS = ["-O3", "-march=native", "-ffast-math", "-fopenmp-simd", "-shared", "-fPIC"]
MAX_JOINTS = 16

_PTR = ctypes.POINTER(ctypes.c_double)
_IPTR = ctypes.POINTER(ctypes.c_int)
_KEEP: list[object] = []  # the temporary folders and libraries live as long as the process


def load() -> tuple[dict[str, Callable[[Robot, np.ndarray, np.ndarray], None]] | None, str]:
    """``({"scalar": fk, "vectorised": fk}, command)`` or ``(None, reason)``."""
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None, "no C compiler (gcc or cc) on PATH: the C reference kernel is skipped"
    tmp = tempfile.TemporaryDirectory(prefix="kincal-cref-")
    _KEEP.append(tmp)
    lib_path = Path(tmp.name) / "libfk_reference.so"
    cmd = [cc, *FLAGS, "-o", str(lib_path), str(SOURCE), "-lmvec", "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        # without glibc's libmvec the vectorised variant falls back to scalar sin/cos
        cmd = [c for c in cmd if c != "-lmvec"]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return None, f"C reference kernel build failed ({' '.join(cmd)}): {proc.stderr.strip()}"
    lib = ctypes.CDLL(str(lib_path))
    _KEEP.append(lib)
    kernels = {}
    for name in ("scalar", "vectorised"):
        fn = getattr(lib, f"fk_{name}")
        fn.restype = None
        fn.argtypes = [ctypes.c_long, ctypes.c_int, *([_PTR] * 5), _IPTR, _PTR, _PTR, _PTR]
        kernels[name] = _wrap(fn)
    return kernels, " ".join(Path(c).name if c == str(SOURCE) else c for c in cmd)


def _wrap(fn: ctypes._CFuncPtr) -> Callable[[Robot, np.ndarray, np.ndarray], None]:
    cache: dict[int, tuple[object, ...]] = {}

    def fk(robot: Robot, q: np.ndarray, out: np.ndarray) -> None:
        """``out[k] = T_base_tool(q[k])``; q (N, n) and out (N, 4, 4) C-contiguous float64."""
        key = id(robot)
        if key not in cache:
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
            cache[key] = (robot, arrays, ptrs)
        ptrs = cache[key][2]
        if q.dtype != np.float64 or not q.flags.c_contiguous or q.shape[1] != robot.n_joints:
            raise ValueError("q: expected a C-contiguous float64 (N, n) array")
        if out.shape != (q.shape[0], 4, 4) or not out.flags.c_contiguous:
            raise ValueError("out: expected a C-contiguous float64 (N, 4, 4) array")
        fn(q.shape[0], robot.n_joints, q.ctypes.data_as(_PTR), ptrs[0], ptrs[1], ptrs[2],  # type: ignore[misc]
           ptrs[3], ptrs[4], ptrs[5], ptrs[6], out.ctypes.data_as(_PTR))  # fmt: skip

    return fk
