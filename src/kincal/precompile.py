"""Compile kincal's numba kernels before the first real run (``kincal compile``).

numba compiles a kernel the first time it is called with new argument types and keeps the
machine code in its cache (next to the module, ``cache=True``, or under ``NUMBA_CACHE_DIR``),
for this CPU and these versions of kincal, numba and Python. On a fresh install the first
calibration therefore pays the compile, several seconds (issue 15). :func:`compile_kernels`
runs small calibrations of a virtual ARIA through the paths a real run takes (a dataset CSV
written and read back, pose data with the three methods, marker data, one pose and a batch of
forward kinematics, a fixture's Monte Carlo evaluation on two virtual robots), so that every kernel is compiled with the argument types kincal passes
it and written to the cache. ``scripts/_venv.sh`` runs it after installing; run ``kincal
compile`` again after upgrading kincal or numba (the cache is keyed on the source files).

What it compiled, and how long that took, comes back as :class:`KernelCache` records, read from
numba's own counters (a dispatcher's cache misses are its compiles, its hits the signatures
loaded from the cache).
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from kincal import _accumulate, _kernels
from kincal.dataset import Dataset, read_csv, write_csv
from kincal.fixture import aria_table2, evaluate_design
from kincal.identification import identify
from kincal.jacobian import identification_jacobian
from kincal.kinematics import forward_kinematics, get_threads, link_frames
from kincal.markers import identify_markers
from kincal.model import Robot, default_identify_mask
from kincal.robots import aria

__all__ = ["KernelCache", "compile_kernels", "kernel_caches"]

#: poses of the warm-up calibrations: enough rows for every method on ARIA's 24 parameters
_POSES = 40
#: marker offsets in the tool frame [m] of the marker warm-up (marker 1 is the tool point)
_OFFSETS = np.array([[0.0, 0.0, 0.0], [0.06, 0.015, -0.02], [-0.035, 0.05, 0.012]])


@dataclass(frozen=True)
class KernelCache:
    """One numba kernel of kincal and its signatures in this process.

    ``compiled``: signatures compiled here; ``loaded``: signatures read from the cache;
    ``seconds``: the compiler's time for the compiled ones; ``cache``: numba's cache folder for
    it; ``stored``: its cache index is in that folder (numba warns, and goes on, when it cannot
    write there: a compile that was not stored is done again by the next process).
    """

    name: str
    compiled: int
    loaded: int
    seconds: float
    cache: str
    stored: bool


def _dispatchers() -> dict[str, numba.core.dispatcher.Dispatcher]:
    """Every numba dispatcher of kincal's kernel modules, by qualified name."""
    out = {}
    for module in (_kernels, _accumulate):
        for attr, value in vars(module).items():
            if isinstance(value, numba.core.dispatcher.Dispatcher):
                out[f"{module.__name__.removeprefix('kincal.')}.{attr}"] = value
    return out


def kernel_caches() -> list[KernelCache]:
    """numba's counters of every kincal kernel called in this process (compiled or loaded)."""
    rows = []
    for name, d in _dispatchers().items():
        stats = d.stats
        compiled = sum(stats.cache_misses.values())
        loaded = sum(stats.cache_hits.values())
        if compiled or loaded:
            seconds = 0.0
            for sig in stats.cache_misses:
                key: Any = sig  # numba's stub says str: the keys are argument-type tuples
                timers = d.get_metadata(key).get("timers", {}) if key in d.overloads else {}
                seconds += float(timers.get("compiler_lock", 0.0))
            code = d.py_func.__code__
            index = (
                f"{Path(code.co_filename).stem}.{d.py_func.__qualname__}-{code.co_firstlineno}"
                f".py{sys.version_info.major}{sys.version_info.minor}.nbi"
            )
            cache = str(stats.cache_path)
            stored = (Path(cache) / index).is_file()
            rows.append(KernelCache(name, compiled, loaded, seconds, cache, stored))
    return rows


def _pose_robot() -> tuple[Robot, Robot, np.ndarray]:
    """ARIA, a copy with its identified parameters off by up to 1 mm / 0.1 deg, joint values."""
    rng = np.random.default_rng(15)
    nominal = aria()
    p = nominal.parameters.copy()
    m = nominal.identify_mask
    step = np.where(nominal.is_length, 1e-3, np.deg2rad(0.1))[m]
    p[m] += rng.uniform(-1.0, 1.0, int(m.sum())) * step
    lo = np.maximum(nominal.limits[:, 0], -np.pi)
    hi = np.minimum(nominal.limits[:, 1], np.pi)
    q = rng.uniform(lo, hi, size=(_POSES, nominal.n_joints))
    return nominal, nominal.with_parameters(p), q


def _warm_poses(tmp: Path) -> None:
    """The pose path of ``kincal calibrate``: a dataset CSV read back, the three methods."""
    nominal, true, q = _pose_robot()
    path = tmp / "poses.csv"
    write_csv(path, Dataset.simulate(true, q), nominal)
    data = read_csv(path, nominal)
    for method in ("ols", "opt1", "opt2"):
        identify(nominal, data, method)
    forward_kinematics(nominal, q[0])  # the one-pose kernel
    link_frames(nominal, q)
    identification_jacobian(nominal, q)


def _warm_markers(tmp: Path) -> None:
    """The marker path of ``kincal calibrate``: three markers, position only."""
    nominal, true, q = _pose_robot()
    mask = default_identify_mask(
        nominal.links, nominal.joint_types, base=False, tool=True, position_only=True,
        frames=np.r_[nominal.base, nominal.tool],
    )  # fmt: skip
    model = nominal.with_identify(mask)
    T = forward_kinematics(true, q)
    M = T[:, None, :3, 3] + np.einsum("nij,kj->nki", T[:, :3, :3], _OFFSETS)
    path = tmp / "markers.csv"
    write_csv(path, Dataset.from_markers(q, M), model)
    data = read_csv(path, model)
    for method in ("ols", "opt1", "opt2"):
        identify_markers(model, data, method)


def _warm_evaluation(tmp: Path) -> None:
    """The Monte Carlo evaluation of a fixture (``kincal design evaluate``, ``kincal study``):
    the Table 2 fixture on two virtual ARIAs, the three methods."""
    del tmp
    evaluate_design(aria_table2(), aria(), robots=2, region_poses=10, workspace_poses=10)


def _warm_threads() -> None:
    """The parallel twins, compiled only when the threads setting asks for them."""
    nominal, _, _ = _pose_robot()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, size=(4 * _kernels.CHUNK, nominal.n_joints))
    forward_kinematics(nominal, q)
    identification_jacobian(nominal, q)


def compile_kernels(progress: Callable[[str], None] | None = None) -> list[KernelCache]:
    """Compile (or load from the cache) every kernel a calibration uses; what happened to each.

    ``progress`` is called with the name of each step before it runs. The parallel kernels are
    included when :func:`kincal.kinematics.get_threads` is above 1 (``KINCAL_THREADS``).
    """
    steps: list[tuple[str, Callable[[Path], None]]] = [
        ("pose data (OLS, OPT1, OPT2)", _warm_poses),
        ("marker data (OLS, OPT1, OPT2)", _warm_markers),
        ("a fixture's Monte Carlo evaluation (2 virtual robots)", _warm_evaluation),
    ]
    if get_threads() > 1:
        steps.append((f"{get_threads()} threads", lambda _: _warm_threads()))
    with tempfile.TemporaryDirectory(prefix="kincal-compile-") as tmp:
        for label, step in steps:
            if progress is not None:
                progress(label)
            step(Path(tmp))
    return kernel_caches()
