"""Single-thread throughput of kincal's kinematics, side by side with pinocchio and numpy.

Measures, for N ARIA poses drawn uniformly inside the joint limits (default N = 100,000):

* kincal ``forward_kinematics``, ``link_frames``, ``identification_jacobian`` (all 42 columns
  and the 24 identified ones) and ``joint_jacobian`` (numba kernels);
* pinocchio on an equivalent model (built here from paper eq. 8, and from a URDF string that
  is generated here too; both verified against kincal to 1e-10 before any timing), called per
  pose in a Python loop: ``pin.forwardKinematics`` + ``data.oMi`` and
  ``pin.computeFrameJacobian``; pinocchio has no batched forward-kinematics API;
* a plain numpy ``(N, 4, 4)`` matmul chain of eq. 6-8;
* a C reference FK kernel of the same chain (``fk_reference.c``, built here with
  ``gcc -O3 -march=native -ffast-math``; see ``c_reference.py``), scalar (libm sin/cos per
  pose) and vectorised (all sin/cos of a block first, glibc libmvec), and a C reference of the
  24-column identification Jacobian (``jacobian_reference.c``: 8 poses per vector, plain and
  streaming stores, with the same kernel in 8-pose lanes writing FK, and variants without the
  stores, with the stores only and with the frames only, which show what bounds it), all
  checked against kincal to 1e-12 before timing; skipped with a message where no compiler
  exists;
* kincal with 2 threads against 1 thread (``kincal.kinematics.set_threads``, in a subprocess
  with ``NUMBA_NUM_THREADS=2``);
* numba's first-call compile time (fresh ``NUMBA_CACHE_DIR``, in a subprocess) against the
  load time from that cache (a second subprocess).

kincal FK and Jacobian (fresh output and ``out=`` buffer) and both C kernels are timed in
interleaved rounds (each round calls each once), so every ratio compares calls made under the
same load; the ratio of the best times is printed with the median and range of the per-round
ratios. The 2-thread probe also prints its CPU time / wall (below 2: the second core was busy)
and the CPU time on 1 thread over that on 2 (twice it: the speed-up of two free cores).

Targets (issue 15; ratios are measured in the same run): FK >= 0.9x the vectorised C kernel;
identification Jacobian (24 columns) >= 0.5x FK; 2 threads >= 1.8x one; one pose per call
< 3 us; and the absolute FK >= 5,000,000 poses/s, Jacobian (42 columns) >= 1,000,000 poses/s
of before. Run ``benchmarks/run.sh`` or
``.venv/bin/python benchmarks/bench_kinematics.py [--n N] [--repeats R]``.
Exit status 1 only when an equivalence check fails; a missed target prints FAIL.
"""

from __future__ import annotations

import os

# single thread, before numpy / numba are imported (also inherited by the subprocesses)
for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from typing import Any  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from kincal import _kernels  # noqa: E402
from kincal.jacobian import identification_jacobian, joint_jacobian, parameter_columns  # noqa: E402
from kincal.kinematics import forward_kinematics, kernel_arguments, link_frames  # noqa: E402
from kincal.model import Robot  # noqa: E402
from kincal.robots import aria  # noqa: E402
from kincal.spatial import rot_x, rot_y, rot_z, xyz_rpy_from_transform  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import c_reference  # noqa: E402

try:
    import pinocchio as pin

    PIN_ERROR = ""
except Exception as exc:  # pragma: no cover - depends on the environment
    pin = None
    PIN_ERROR = f"{type(exc).__name__}: {exc}"

FK_TARGET = 5_000_000.0
JAC_TARGET = 1_000_000.0
EQUIV_TOL = 1e-10
C_TOL = 1e-12
FK_OVER_C_TARGET = 0.9
JAC_OVER_FK_TARGET = 0.5
THREADS_TARGET = 1.8
ONE_POSE_TARGET_US = 3.0
#: a chunk of the streamed identification (kincal._accumulate), timed in CHUNK_CALLS calls
CHUNK_POSES = 256
CHUNK_CALLS = 200
#: the in-cache comparison with the C kernels: 2,048 poses (a 2.4 MB Jacobian, in the last-level
#: cache; enough poses per call that the C wrappers' ~10 us of ctypes set-up stays below 5 %)
CACHE_POSES = 2048
CACHE_CALLS = 25

#: the C Jacobian kernels timed (c_reference.JACOBIAN_KERNELS) and their table rows
C_JACOBIAN_ROWS = {
    "lanes_nt": "C reference Jacobian, 24 cols, streaming",
    "lanes": "C reference Jacobian, 24, plain stores",
    "nostore": "C Jacobian, 24, without the stores",
    "frames": "C Jacobian, frames and tool point only",
    "fill": "C Jacobian's stores only, plain",
    "fill_nt": "C Jacobian's stores only, streaming",
}

Array = np.ndarray


# -- timing ---------------------------------------------------------------------------------
#: the clock of the single-thread rows: "cpu" (this thread's CPU time, time.thread_time: on a
#: shared machine it leaves out the time other processes hold the core) or "wall"
CLOCK = ["cpu"]


def best_of(fn: Callable[[], object], repeats: int) -> float:
    """Best time [s] of ``repeats`` calls after one warm-up call (clock: ``CLOCK``)."""
    clock = time.thread_time if CLOCK[0] == "cpu" else time.perf_counter
    fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def rounds(tasks: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Times [s] of every task in each of ``repeats`` rounds, the tasks interleaved within a
    round (one warm-up call each first), so that a same-run ratio compares calls made under the
    same machine load. Clock: ``CLOCK``."""
    clock = time.thread_time if CLOCK[0] == "cpu" else time.perf_counter
    for fn in tasks.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in tasks}
    for _ in range(repeats):
        for name, fn in tasks.items():
            t0 = clock()
            fn()
            times[name].append(clock() - t0)
    return times


def ratio_spread(num: list[float], den: list[float]) -> str:
    """``den/num`` rate ratio of the best times, and the median [min, max] of the per-round
    ratios (a rate ratio: time of ``den`` over time of ``num``)."""
    per_round = np.array(den) / np.array(num)
    best = min(den) / min(num)
    lo, med, hi = np.min(per_round), np.median(per_round), np.max(per_round)
    return f"{best:6.2f} x   (per round: median {med:.2f}, range {lo:.2f}-{hi:.2f})"


def random_joints(robot: Robot, rng: np.random.Generator, n: int) -> Array:
    """Uniform joint values inside the limits, shape (n, n_joints) [rad, m]."""
    return rng.uniform(robot.limits[:, 0], robot.limits[:, 1], size=(n, robot.n_joints))


def test_robots(rng: np.random.Generator) -> list[Robot]:
    """ARIA, a perturbed ARIA with beta != 0 and a base/tool, and one with a prismatic joint."""
    nominal = aria()
    out = [nominal]
    for prismatic in (False, True):
        links = nominal.links.copy()
        links[:, [0, 3]] += rng.uniform(-0.3, 0.3, size=(6, 2))
        links[:, [1, 2]] += rng.uniform(-0.05, 0.05, size=(6, 2))
        links[:, 4] = rng.uniform(-0.2, 0.2, size=6)
        types = ["revolute"] * 6
        limits = nominal.limits.copy()
        if prismatic:
            types[2] = "prismatic"
            limits[2] = [-0.2, 0.3]
        base = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-np.pi, np.pi, 3)]
        tool = np.r_[rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 3)]
        out.append(
            Robot(links=links, joint_types=tuple(types), limits=limits, base=base, tool=tool)  # type: ignore[arg-type]
        )
    return out


# -- eq. 8 split at the joint: A_i = [Rz(theta_i) (Tz(d_i))] J_i(q_i) [remainder_i] ------------
def _h(R: Array | None = None, p: Array | None = None) -> Array:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def joint_split(robot: Robot) -> tuple[list[Array], Array]:
    """Joint placements and tip placement realising eq. 6-8 with RZ / PZ joints.

    ``A_i(q) = Rz(theta_i) Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)`` (revolute) or
    ``Rz(theta_i) Tz(d_i) Tz(q_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)`` (prismatic). Joint i's
    placement in joint i-1 is the remainder of link i-1 followed by the constant head of link i
    (``T_base_0`` for i = 1); the tip is the remainder of link n followed by ``T_n_tool``.
    Returns (placements (n, 4x4), tip 4x4).
    """
    placements = []
    prev = robot.T_base_0
    for i in range(robot.n_joints):
        theta, d, a, alpha, beta = robot.links[i]
        head = _h(rot_z(theta))
        tail = _h(p=np.array([a, 0.0, 0.0])) @ _h(rot_x(alpha)) @ _h(rot_y(beta))
        if robot.joint_types[i] == "revolute":
            tail = _h(p=np.array([0.0, 0.0, d])) @ tail
        else:
            head = head @ _h(p=np.array([0.0, 0.0, d]))
        placements.append(prev @ head)
        prev = tail
    return placements, prev @ robot.T_n_tool


def pinocchio_model(robot: Robot) -> tuple[Any, int]:
    """A pinocchio Model with one JointModelRZ / PZ per link and an OP_FRAME at the tool."""
    assert pin is not None
    placements, tip = joint_split(robot)
    model = pin.Model()
    model.name = robot.name
    parent = 0
    for i, M in enumerate(placements):
        jm = pin.JointModelRZ() if robot.joint_types[i] == "revolute" else pin.JointModelPZ()
        parent = model.addJoint(parent, jm, pin.SE3(M), f"joint{i + 1}")
    frame = pin.Frame("tool", parent, pin.SE3(tip), pin.FrameType.OP_FRAME)
    tool_id = model.addFrame(frame)
    return model, tool_id


def _origin(T: Array) -> str:
    xyz, rpy = xyz_rpy_from_transform(T)
    f = " ".join(repr(float(v)) for v in xyz)
    g = " ".join(repr(float(v)) for v in rpy)
    return f'<origin xyz="{f}" rpy="{g}"/>'


def urdf_from_robot(robot: Robot) -> str:
    """A URDF of the same chain (fixed base joint, RZ/PZ joints, fixed tool joint).

    URDF ``rpy`` is ``Rz(yaw) Ry(pitch) Rx(roll)``, the same as kincal's ``rpy_zyx``.
    """
    placements, tip = joint_split(robot)
    n = robot.n_joints
    parts = [f'<robot name="{robot.name}">', '<link name="world"/>']
    parts += [f'<link name="link{i}"/>' for i in range(n + 1)] + ['<link name="tool"/>']
    parts.append('<joint name="base" type="fixed"><parent link="world"/><child link="link0"/>'
                 f"{_origin(np.eye(4))}</joint>")  # fmt: skip
    for i in range(n):
        kind = "revolute" if robot.joint_types[i] == "revolute" else "prismatic"
        lo, hi = (float(v) for v in robot.limits[i])
        parts.append(
            f'<joint name="joint{i + 1}" type="{kind}"><parent link="link{i}"/>'
            f'<child link="link{i + 1}"/>{_origin(placements[i])}<axis xyz="0 0 1"/>'
            f'<limit lower="{lo!r}" upper="{hi!r}" effort="1" velocity="1"/></joint>'
        )
    parts.append(f'<joint name="tool_joint" type="fixed"><parent link="link{n}"/><child link="tool"/>'
                 f"{_origin(tip)}</joint>")  # fmt: skip
    parts.append("</robot>")
    return "\n".join(parts)


def pin_fk(model: Any, data: Any, q: Array, frame_id: int) -> Array:
    """Tool poses by a per-pose Python loop: forwardKinematics, then oMi of the last joint."""
    tip = model.frames[frame_id].placement
    jid = model.frames[frame_id].parentJoint
    out = np.empty((q.shape[0], 4, 4))
    for k in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[k])
        out[k] = (data.oMi[jid] * tip).homogeneous
    return out


def pin_fk_frames(model: Any, data: Any, q: Array, frame_id: int) -> Array:
    """Tool poses through framesForwardKinematics + data.oMf (used for the URDF model)."""
    out = np.empty((q.shape[0], 4, 4))
    for k in range(q.shape[0]):
        pin.framesForwardKinematics(model, data, q[k])
        out[k] = data.oMf[frame_id].homogeneous
    return out


def pin_fk_only(model: Any, data: Any, q: Array) -> None:
    """forwardKinematics per pose without reading the result (pinocchio's floor)."""
    for k in range(q.shape[0]):
        pin.forwardKinematics(model, data, q[k])


def pin_jacobian(model: Any, data: Any, q: Array, frame_id: int) -> Array:
    """Tool-point joint Jacobian (v, omega) in the base frame, per pose (LOCAL_WORLD_ALIGNED)."""
    out = np.empty((q.shape[0], 6, model.nv))
    ref = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    for k in range(q.shape[0]):
        out[k] = pin.computeFrameJacobian(model, data, q[k], frame_id, ref)
    return out


# -- plain numpy ------------------------------------------------------------------------------
def numpy_fk(robot: Robot, q: Array) -> Array:
    """Eq. 6-8 as a batched numpy chain: T = T_base_0 @ Rz(q_i + theta_i) @ K_i ... @ T_n_tool."""
    N = q.shape[0]
    T = np.broadcast_to(robot.T_base_0, (N, 4, 4))
    for i in range(robot.n_joints):
        theta, d, a, alpha, beta = robot.links[i]
        K = _h(p=np.array([a, 0.0, 0.0])) @ _h(rot_x(alpha)) @ _h(rot_y(beta))
        A = np.zeros((N, 4, 4))
        if robot.joint_types[i] == "revolute":
            phi = q[:, i] + theta
            A[:, 2, 3] = d
        else:
            phi = np.full(N, theta)
            A[:, 2, 3] = d + q[:, i]
        c, s = np.cos(phi), np.sin(phi)
        A[:, 0, 0] = c
        A[:, 0, 1] = -s
        A[:, 1, 0] = s
        A[:, 1, 1] = c
        A[:, 2, 2] = 1.0
        A[:, 3, 3] = 1.0
        T = T @ (A @ K)
    return T @ robot.T_n_tool


# -- numba compile vs cache ---------------------------------------------------------------------
_COMPILE_PROBE = r"""
import json, time
t0, c0 = time.perf_counter(), time.process_time()
import numba
import numpy as np
from kincal.robots import aria
from kincal.kinematics import forward_kinematics, link_frames
from kincal.jacobian import identification_jacobian, joint_jacobian
out = {"import kincal (+numba)": [time.perf_counter() - t0, time.process_time() - c0]}
@numba.njit(cache=False)  # defined in this probe's string: not cacheable, compiled every time
def _floor(q):
    return q[0, 0] + 1.0
r = aria()
q1, q = np.zeros((1, 6)), np.zeros((100, 6))
for name, fn in [("numba floor: a one-line kernel", lambda: _floor(q)),
                 ("forward_kinematics, 1 pose", lambda: forward_kinematics(r, q1)),
                 ("forward_kinematics, 100 poses", lambda: forward_kinematics(r, q)),
                 ("link_frames", lambda: link_frames(r, q)),
                 ("identification_jacobian", lambda: identification_jacobian(r, q, "all")),
                 ("joint_jacobian", lambda: joint_jacobian(r, q))]:
    t, c = time.perf_counter(), time.process_time()
    fn()
    first = [time.perf_counter() - t, time.process_time() - c]
    steady = float("inf")
    for _ in range(20):
        t = time.perf_counter(); fn(); steady = min(steady, time.perf_counter() - t)
    out[name] = first + [steady]
print(json.dumps(out))
"""


_KERNEL_PROBE = r"""
import json, time
import numpy as np
from kincal import _accumulate as A, _kernels as K
from kincal.kinematics import kernel_arguments
from kincal.robots import aria
P = kernel_arguments(aria()).packed
q = np.zeros((100, 6))
plan = K.column_plan(6, np.arange(24, dtype=np.int64))
J, T = np.empty(100 * 144), np.empty(100 * 16)
J3, T3, e = np.zeros((100, 6, 24)), np.tile(np.eye(4), (100, 1, 1)), np.empty((100, 6))
w, sw, rot = np.ones(6), np.ones(100), np.arange(13, dtype=np.int64)
Ap, Ar, Aw = np.empty((300, 25)), np.empty((300, 14)), np.empty((600, 25))
U, r6, d = np.zeros((100, 3, 3)), np.zeros((100, 6)), np.empty(100)
out = {}
for name, fn in [
    ("fk_pose_kernel (1-4 poses)", lambda: K.fk_pose_kernel(q[:1], P, np.empty((1, 4, 4)))),
    ("chain_range, FK mode (all modes)", lambda: K.chain_range(q, P, K.NO_PLAN, 0, T, T, 0, 100)),
    ("chain_range, Jacobian mode", lambda: K.chain_range(q, P, plan, 2, J, J, 0, 100)),
    ("chain_range, fused pose+Jacobian", lambda: K.chain_range(q, P, plan, 3, J, T, 0, 100)),
    ("_accumulate.split_weighted_rows", lambda: A.split_weighted_rows(T3, T3, J3, w, sw, rot, Ap, Ar, e)),
    ("_accumulate.deleted_residuals", lambda: A.deleted_residuals(r6, U, U, 0, d)),
    ("_accumulate.weighted_rows", lambda: A.weighted_rows(T3, T3, J3, w, sw, 6, Aw, 0, e)),
    ("_accumulate.pose_errors", lambda: A.pose_errors(T3, T3, e)),
]:
    c = time.process_time()
    fn()
    out[name] = time.process_time() - c
print(json.dumps(out))
"""


_THREADS_PROBE = r"""
import json, os, sys, time
import numpy as np
from kincal.kinematics import forward_kinematics, set_threads
from kincal.jacobian import identification_jacobian
from kincal.robots import aria
N, repeats = int(sys.argv[1]), int(sys.argv[2])
r = aria()
q = np.random.default_rng(7).uniform(r.limits[:, 0], r.limits[:, 1], size=(N, 6))
out = np.empty((N, 4, 4))
jout = np.empty((N, 6, int(r.identify_mask.sum())))
res = {"cpus": len(os.sched_getaffinity(0)), "load": os.getloadavg()[0]}
for label, fn in (("fk", lambda: forward_kinematics(r, q, out=out)),
                  ("jac24", lambda: identification_jacobian(r, q, out=jout))):
    for threads in (1, 2):
        set_threads(threads)
        fn()
    for _ in range(repeats):  # 1 and 2 threads interleaved: both see the same machine load
        for threads in (1, 2):
            set_threads(threads)
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            key = f"{label}_{threads}"
            if wall < res.get(key, float("inf")):
                res[key], res[key + "_cpu"] = wall, cpu
            res.setdefault(key + "_all", []).append(wall)
set_threads(1)
import numba
res["layer"] = numba.threading_layer()
print(json.dumps(res))
"""


def thread_times(n: int, repeats: int) -> dict[str, Any]:
    """Best wall times [s] (and the process CPU time of that call) of FK and the 24-column
    Jacobian on 1 and 2 threads, 1 and 2 interleaved (a subprocess with NUMBA_NUM_THREADS=2);
    also the CPUs the process may run on and the 1-minute load average."""
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = subprocess.run(
        [sys.executable, "-c", _THREADS_PROBE, str(n), str(repeats)], env=env,
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"threads probe failed:\n{proc.stderr}")
    return dict(json.loads(proc.stdout.strip().splitlines()[-1]))


def verify_c(
    kernels: dict[str, Any], jacobians: dict[str, Any] | None, rng: np.random.Generator
) -> list[str]:
    """Check the C FK kernels and the C Jacobian (plain and streaming stores: all columns and
    the identified ones, into an output that starts 16 bytes past a 64-byte line and into one
    on a line) against kincal on the test robots (500 poses each, and 13: a remainder)."""
    failures = []
    for k, robot in enumerate(test_robots(rng)):
        q = random_joints(robot, rng, 500)
        T = forward_kinematics(robot, q)
        errs = []
        for name, fn in kernels.items():
            out = np.empty((q.shape[0], 4, 4))
            fn(robot, q, out)
            err = float(np.abs(out - T).max())
            errs.append(f"|FK - C {name}| = {err:.1e}")
            if not err <= C_TOL:
                failures.append(f"robot {k}: C {name} kernel differs from kincal by {err:.2e}")
        err_j = 0.0
        for which in ("identified", "all") if jacobians is not None else ():
            cols = parameter_columns(robot, which)
            for N in (500, 13):
                J = identification_jacobian(robot, q[:N], which)
                for name in ("lanes", "lanes_nt"):
                    for lead in (0, 2):  # out on a 64-byte line, 16 bytes past one
                        raw = np.full(N * J[0].size + 16, np.nan)
                        a = (-(raw.ctypes.data // 8)) % 8 + lead
                        out = raw[a : a + J.size].reshape(J.shape)
                        jacobians[name](robot, q[:N], cols, out)  # type: ignore[index]
                        err_j = max(err_j, float(np.abs(out - J).max()))
        if jacobians is not None:
            errs.append(f"|Jacobian - C Jacobian| = {err_j:.1e}")
            if not err_j <= C_TOL:
                failures.append(f"robot {k}: the C Jacobian differs from kincal by {err_j:.2e}")
        print(f"  robot {k} ({robot.joint_types.count('prismatic')} prismatic): {', '.join(errs)}")
    return failures


def _probe(code: str, cache: str, name: str) -> dict[str, Any]:
    """Run a probe script with ``NUMBA_CACHE_DIR=cache``; the JSON of its last output line."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=False)  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"{name} failed:\n{proc.stderr}")
    out: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def compile_times() -> dict[str, dict[str, Any]]:
    """First-call times in a fresh NUMBA_CACHE_DIR (cold compile) and again (cache load)."""
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="kincal-numba-cache-") as cache:
        for label in ("cold", "cached"):
            results[label] = _probe(_COMPILE_PROBE, cache, "compile probe")
    with tempfile.TemporaryDirectory(prefix="kincal-numba-cache-") as cache:
        results["kernels"] = _probe(_KERNEL_PROBE, cache, "kernel compile probe")
    return results


# -- main -------------------------------------------------------------------------------------
def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def verify_pinocchio(rng: np.random.Generator) -> list[str]:
    """Check the pinocchio models (eq. 8 and URDF) against kincal; returns failure lines."""
    assert pin is not None
    failures = []
    for k, robot in enumerate(test_robots(rng)):
        q = random_joints(robot, rng, 500)
        T = forward_kinematics(robot, q)
        J = joint_jacobian(robot, q)
        model, fid = pinocchio_model(robot)
        data = model.createData()
        e_fk = float(np.abs(pin_fk(model, data, q, fid) - T).max())
        e_j = float(np.abs(pin_jacobian(model, data, q, fid) - J).max())
        umodel = pin.buildModelFromXML(urdf_from_robot(robot))
        ufid = umodel.getFrameId("tool", pin.FrameType.BODY)
        e_u = float(np.abs(pin_fk_frames(umodel, umodel.createData(), q, ufid) - T).max())
        print(f"  robot {k} ({robot.joint_types.count('prismatic')} prismatic): "
              f"|FK - pin| = {e_fk:.1e}, |J - pin J| = {e_j:.1e}, |FK - pin(URDF)| = {e_u:.1e}")  # fmt: skip
        for name, err in (("FK", e_fk), ("joint Jacobian", e_j), ("URDF FK", e_u)):
            if not err <= EQUIV_TOL:
                failures.append(f"robot {k}: {name} differs from pinocchio by {err:.2e}")
    return failures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000, help="poses per batch")
    parser.add_argument("--repeats", type=int, default=10, help="timed repeats (best is kept)")
    parser.add_argument("--pin-poses", type=int, default=20_000,
                        help="poses in the per-pose pinocchio loops")  # fmt: skip
    parser.add_argument("--no-compile", action="store_true", help="skip the compile-time probe")
    parser.add_argument("--no-threads", action="store_true", help="skip the 2-thread probe")
    parser.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                        help="single-thread rows: thread CPU time (default) or wall time")  # fmt: skip
    args = parser.parse_args(argv)
    CLOCK[0] = args.clock

    print("# bench_kinematics: single-thread kinematics throughput (and a 2-thread probe)")
    print(f"date     {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}")  # noqa: UP017
    print(f"machine  {machine()}")
    pin_version = pin.__version__ if pin is not None else "unavailable"
    print(f"versions python {platform.python_version()}, numpy {np.__version__}, "
          f"numba {numba.__version__}, pinocchio {pin_version}")  # fmt: skip
    print(f"threads  NUMBA_NUM_THREADS={os.environ['NUMBA_NUM_THREADS']}, "
          f"OMP/OPENBLAS/MKL=1; N = {args.n:,}, best of {args.repeats}, "
          f"clock {args.clock}")  # fmt: skip

    rng = np.random.default_rng(20240501)
    robot = aria()
    q = random_joints(robot, rng, args.n)
    rows: list[tuple[str, int, float, float | None]] = []  # label, poses, seconds, target

    def add(label: str, n: int, fn: Callable[[], object], target: float | None = None) -> float:
        t = best_of(fn, args.repeats)
        rows.append((label, n, t, target))
        return n / t

    # correctness of the comparators first
    T = forward_kinematics(robot, q)
    e_np = float(np.abs(numpy_fk(robot, q[:1000]) - T[:1000]).max())
    print(f"\ncheck    |kincal FK - numpy chain| = {e_np:.1e} (1000 poses)")
    failures = [] if e_np <= EQUIV_TOL else [f"numpy chain differs by {e_np:.2e}"]
    if pin is not None:
        print("check    pinocchio models equivalent to kincal (500 poses each):")
        failures += verify_pinocchio(rng)
    else:
        print(f"check    pinocchio unavailable ({PIN_ERROR}); install: "
              ".venv/bin/python -m pip install pin")  # fmt: skip
    c_kernels, c_message = c_reference.load()
    c_jacobians = c_reference.load_jacobian()
    if c_kernels is not None:
        print(f"check    C reference kernels equivalent to kincal (500 poses each), built with\n"
              f"         {c_message}")  # fmt: skip
        failures += verify_c(c_kernels, c_jacobians, rng)
    else:
        print(f"check    C reference kernel skipped: {c_message}")
    for f in failures:
        print(f"EQUIVALENCE FAIL  {f}")

    N = args.n
    R = args.repeats
    buf = np.empty((N, 4, 4))
    cols24 = int(robot.identify_mask.sum())
    jbuf = np.empty((N, 6, cols24))
    # the same-run block: kincal and the C kernels interleaved round by round
    same: dict[str, Callable[[], object]] = {
        "fk": lambda: forward_kinematics(robot, q),
        "fk_out": lambda: forward_kinematics(robot, q, out=buf),
        "jac24": lambda: identification_jacobian(robot, q, "identified"),
        "jac24_out": lambda: identification_jacobian(robot, q, "identified", out=jbuf),
    }
    # the fused pose+Jacobian kernel of the streamed identification (kernel level)
    packed = kernel_arguments(robot).packed
    cols_id = parameter_columns(robot)
    plan_id = _kernels.column_plan(robot.n_joints, cols_id)
    tbuf = np.empty((N, 4, 4))
    same["fused_out"] = lambda: _kernels.jacobian_pose_kernel(q, packed, plan_id, jbuf, tbuf)
    if c_kernels is not None and not failures:
        for name, fn in c_kernels.items():
            same[f"c_{name}"] = lambda fn=fn: fn(robot, q, buf)
    if c_jacobians is not None and not failures:
        for name in C_JACOBIAN_ROWS:
            same[f"cj_{name}"] = lambda fn=c_jacobians[name]: fn(robot, q, cols_id, jbuf)
    st = rounds(same, R)
    # a chunk of the streamed identification (256 poses, output in cache), kernel level
    qc = np.ascontiguousarray(q[:CHUNK_POSES])
    cb, cj, ct = (
        np.empty((CHUNK_POSES, 4, 4)),
        np.empty((CHUNK_POSES, 6, cols24)),
        np.empty((CHUNK_POSES, 4, 4)),
    )

    def repeat(fn: Callable[[], object], calls: int = CHUNK_CALLS) -> Callable[[], None]:
        def run() -> None:
            for _ in range(calls):
                fn()

        return run

    chunk = rounds({
        "fk": repeat(lambda: _kernels.fk_kernel(qc, packed, cb)),
        "jac24": repeat(lambda: _kernels.jacobian_kernel(qc, packed, plan_id, cj)),
        "fused": repeat(lambda: _kernels.jacobian_pose_kernel(qc, packed, plan_id, cj, ct)),
    }, R)  # fmt: skip
    # the same kernels with the output in cache, beside the C Jacobian (the machine's limit
    # there: no write-back to memory)
    cache: dict[str, list[float]] = {}
    if c_jacobians is not None and not failures:
        qh = np.ascontiguousarray(q[:CACHE_POSES])
        hb, hj = np.empty((CACHE_POSES, 4, 4)), np.empty((CACHE_POSES, 6, cols24))
        in_cache = {
            "fk": lambda: _kernels.fk_kernel(qh, packed, hb),
            "jac24": lambda: _kernels.jacobian_kernel(qh, packed, plan_id, hj),
        }
        for name in ("lanes", "lanes_nt", "nostore"):
            in_cache[f"cj_{name}"] = lambda fn=c_jacobians[name]: fn(robot, qh, cols_id, hj)
        cache = rounds({k: repeat(fn, CACHE_CALLS) for k, fn in in_cache.items()}, R)
    fk_rate = N / min(st["fk"])
    rows.append(("kincal forward_kinematics", N, min(st["fk"]), FK_TARGET))
    rows.append(("kincal forward_kinematics(out=buffer)", N, min(st["fk_out"]), None))
    rows.append(("kincal identification_jacobian, 24 cols", N, min(st["jac24"]), None))
    rows.append(("kincal identification_jacobian(out=), 24", N, min(st["jac24_out"]), None))
    rows.append(("kincal fused pose+Jacobian kernel (out=), 24", N, min(st["fused_out"]), None))
    c_rates: dict[str, float] = {}
    for name in ("scalar", "vectorised", "lanes"):
        if f"c_{name}" in st:
            c_rates[name] = N / min(st[f"c_{name}"])
            rows.append((f"C reference FK, {name} (into a buffer)", N, min(st[f"c_{name}"]), None))
    for name, label in C_JACOBIAN_ROWS.items():
        if f"cj_{name}" in st:
            rows.append((label, N, min(st[f"cj_{name}"]), None))
    add("kincal link_frames (n + 1 frames)", N, lambda: link_frames(robot, q))
    jac_rate = add(
        "kincal identification_jacobian, 42 cols", N,
        lambda: identification_jacobian(robot, q, "all"), JAC_TARGET,
    )  # fmt: skip
    jj_rate = add("kincal joint_jacobian", N, lambda: joint_jacobian(robot, q))
    Nn = min(N, 20_000)
    np_rate = add("numpy (N,4,4) matmul chain", Nn, lambda: numpy_fk(robot, q[:Nn]))
    q1 = [np.ascontiguousarray(q[k : k + 1]) for k in range(min(N, 2_000))]

    def one_pose_calls() -> None:
        for qk in q1:
            forward_kinematics(robot, qk)

    one_rate = add("kincal forward_kinematics, 1 pose per call", len(q1), one_pose_calls)

    pin_fk_rate = pin_j_rate = pin_floor_rate = None
    if pin is not None and not failures:
        model, fid = pinocchio_model(robot)
        data = model.createData()
        qp = np.ascontiguousarray(q[: args.pin_poses])
        Np = qp.shape[0]
        reps = max(3, args.repeats // 2)
        t = best_of(lambda: pin_fk(model, data, qp, fid), reps)
        rows.append(("pinocchio forwardKinematics + oMi, loop", Np, t, None))
        pin_fk_rate = Np / t
        t = best_of(lambda: pin_fk_only(model, data, qp), reps)
        rows.append(("pinocchio forwardKinematics only, loop", Np, t, None))
        pin_floor_rate = Np / t
        t = best_of(lambda: pin_jacobian(model, data, qp, fid), reps)
        rows.append(("pinocchio computeFrameJacobian, loop", Np, t, None))
        pin_j_rate = Np / t
        batched = [n for n in dir(pin) if "InParallel" in n]
        print(f"note     pinocchio batched APIs: {', '.join(batched) or 'none'} "
              "(no batched forward kinematics or Jacobian); loops are per pose")  # fmt: skip
    elif pin is None:
        print("note     pinocchio unavailable: its rows are skipped")

    print(f"\n{'what':44s} {'poses':>9s} {'best [ms]':>10s} {'poses/s':>13s} "
          f"{'target':>11s}  status")  # fmt: skip
    for label, n, t, target in rows:
        rate = n / t
        tgt = f"{target:>11,.0f}" if target else " " * 11
        status = "" if target is None else ("PASS" if rate >= target else "FAIL")
        print(f"{label:44s} {n:9,d} {t * 1e3:10.2f} {rate:13,.0f} {tgt}  {status}")
    print(f"\nratios   same run, {R} interleaved rounds: best / best, and the spread of the "
          "per-round ratios")  # fmt: skip
    verdicts = []

    def verdict(label: str, ok: bool) -> None:
        verdicts.append(f"{label}: {'PASS' if ok else 'FAIL'}")

    for name in c_rates:
        print(f"ratio    kincal FK(out=) / C {name + ' kernel':17s} = "
              f"{ratio_spread(st['fk_out'], st[f'c_{name}'])}")  # fmt: skip
    if "vectorised" in c_rates:
        vec = min(st["c_vectorised"]) / min(st["fk_out"])
        verdict(f"FK >= {FK_OVER_C_TARGET}x C vectorised", vec >= FK_OVER_C_TARGET)
    if "cj_lanes_nt" in st:
        cjt = st["cj_lanes_nt"]
        print(f"ratio    C Jacobian (24, streaming) / C FK vectorised = "
              f"{ratio_spread(cjt, st['c_vectorised'])}")  # fmt: skip
        print(f"ratio    C Jacobian (24, streaming) / C FK in lanes   = "
              f"{ratio_spread(cjt, st['c_lanes'])}")  # fmt: skip
        print(f"ratio    C Jacobian (24, streaming) / kincal FK(out=) = "
              f"{ratio_spread(cjt, st['fk_out'])}")  # fmt: skip
        print(f"ratio    C Jacobian (24, plain stores) / kincal FK    = "
              f"{ratio_spread(st['cj_lanes'], st['fk_out'])}")  # fmt: skip
        print(f"ratio    kincal Jacobian (24, out=) / C Jacobian      = "
              f"{ratio_spread(st['jac24_out'], cjt)}")  # fmt: skip
        print(f"limit    C Jacobian (24) without its stores / kincal FK = "
              f"{ratio_spread(st['cj_nostore'], st['fk_out'])}")  # fmt: skip
        print(f"limit    C streaming stores alone / kincal FK         = "
              f"{ratio_spread(st['cj_fill_nt'], st['fk_out'])}")  # fmt: skip
    print(f"ratio    kincal Jacobian (24) / FK, out= both    = "
          f"{ratio_spread(st['jac24_out'], st['fk_out'])}")  # fmt: skip
    print(f"ratio    kincal Jacobian (24) / FK, fresh output = "
          f"{ratio_spread(st['jac24'], st['fk'])}")  # fmt: skip
    print(f"ratio    kincal fused pose+Jacobian / FK, out=  = "
          f"{ratio_spread(st['fused_out'], st['fk_out'])}")  # fmt: skip
    print(f"chunk    {CHUNK_POSES} poses x {CHUNK_CALLS} calls (kernel level, output in cache): "
          f"FK {CHUNK_POSES / min(chunk['fk']) * CHUNK_CALLS:,.0f}/s, Jacobian (24) "
          f"{CHUNK_POSES / min(chunk['jac24']) * CHUNK_CALLS:,.0f}/s, fused "
          f"{CHUNK_POSES / min(chunk['fused']) * CHUNK_CALLS:,.0f}/s")  # fmt: skip
    print(f"ratio    chunk Jacobian (24) / FK             = "
          f"{ratio_spread(chunk['jac24'], chunk['fk'])}")  # fmt: skip
    print(f"ratio    chunk fused pose+Jacobian / FK       = "
          f"{ratio_spread(chunk['fused'], chunk['fk'])}")  # fmt: skip
    if cache:
        mb = CACHE_POSES * 6 * cols24 * 8 / 1e6
        print(f"cache    {CACHE_POSES:,} poses x {CACHE_CALLS} calls (a {mb:.1f} MB Jacobian, in "
              f"the last-level cache): kincal FK {CACHE_POSES / min(cache['fk']) * CACHE_CALLS:,.0f}"
              f"/s, Jacobian (24) {CACHE_POSES / min(cache['jac24']) * CACHE_CALLS:,.0f}/s, C "
              f"Jacobian {CACHE_POSES / min(cache['cj_lanes']) * CACHE_CALLS:,.0f}/s")  # fmt: skip
        print(f"ratio    in cache: kincal Jacobian (24) / FK      = "
              f"{ratio_spread(cache['jac24'], cache['fk'])}")  # fmt: skip
        print(f"ratio    in cache: kincal Jacobian / C Jacobian   = "
              f"{ratio_spread(cache['jac24'], cache['cj_lanes'])}")  # fmt: skip
        print(f"limit    in cache: C Jacobian (24, plain) / kincal FK     = "
              f"{ratio_spread(cache['cj_lanes'], cache['fk'])}")  # fmt: skip
        print(f"limit    in cache: C Jacobian (24, streaming) / kincal FK = "
              f"{ratio_spread(cache['cj_lanes_nt'], cache['fk'])}")  # fmt: skip
        print(f"limit    in cache: C Jacobian without stores / kincal FK  = "
              f"{ratio_spread(cache['cj_nostore'], cache['fk'])}")  # fmt: skip
    jac_fk = min(st["fk_out"]) / min(st["jac24_out"])
    verdict(f"Jacobian (24) >= {JAC_OVER_FK_TARGET}x FK (out=)", jac_fk >= JAC_OVER_FK_TARGET)
    jac_fk_plain = min(st["fk"]) / min(st["jac24"])
    verdict(f"Jacobian (24) >= {JAC_OVER_FK_TARGET}x FK (fresh output)",
            jac_fk_plain >= JAC_OVER_FK_TARGET)  # fmt: skip
    if pin_fk_rate:
        print(f"ratio    kincal FK / pinocchio FK + oMi loop    = {fk_rate / pin_fk_rate:8.1f} x")
    if pin_floor_rate:
        print(
            f"ratio    kincal FK / pinocchio FK-only loop     = {fk_rate / pin_floor_rate:8.1f} x"
        )
    if pin_j_rate:
        print(f"ratio    kincal joint_jacobian / pinocchio loop = {jj_rate / pin_j_rate:8.1f} x")
    print(f"ratio    kincal FK / numpy chain                = {fk_rate / np_rate:8.1f} x")
    one_us = 1e6 / one_rate
    print(f"per call kincal forward_kinematics, 1 pose      = {one_us:8.2f} us")
    if pin_floor_rate:
        print(f"per call pinocchio forwardKinematics, 1 pose    = {1e6 / pin_floor_rate:8.2f} us")
    verdict(f"1 pose < {ONE_POSE_TARGET_US} us", one_us < ONE_POSE_TARGET_US)
    verdict(f"FK >= {FK_TARGET:,.0f}/s", fk_rate >= FK_TARGET)
    verdict(f"Jacobian (42) >= {JAC_TARGET:,.0f}/s", jac_rate >= JAC_TARGET)
    if not args.no_threads:
        tt = thread_times(N, R)
        print(f"\nthreads  NUMBA_NUM_THREADS=2 subprocess, 1 and 2 threads interleaved, best of "
              f"{R}, N = {N:,}, out= buffers; the process may run on {tt['cpus']} CPUs, "
              f"load average {tt['load']:.1f}")  # fmt: skip
        for label, key in (("forward_kinematics", "fk"), ("identification_jacobian, 24", "jac24")):
            r1, r2 = N / tt[f"{key}_1"], N / tt[f"{key}_2"]
            per_round = np.array(tt[f"{key}_1_all"]) / np.array(tt[f"{key}_2_all"])
            cores = tt[f"{key}_2_cpu"] / tt[f"{key}_2"]
            eff = tt[f"{key}_1_cpu"] / tt[f"{key}_2_cpu"]
            print(f"  {label:30s} 1 thread {r1:12,.0f}/s  2 threads {r2:12,.0f}/s  "
                  f"ratio {r2 / r1:5.2f} x (per round {np.min(per_round):.2f}-"
                  f"{np.max(per_round):.2f})")  # fmt: skip
            print(f"  {'':30s} on 2 threads: CPU time / wall {cores:.2f} (2 = both cores ours); "
                  f"CPU time 1 thread / 2 threads {eff:.2f} (2 x this = the speed-up two "
                  "free cores would give)")  # fmt: skip
        ratio = tt["fk_1"] / tt["fk_2"]
        print(f"  threading layer {tt['layer']}")
        verdict(f"FK 2 threads >= {THREADS_TARGET}x 1 thread", ratio >= THREADS_TARGET)
    print("targets  " + "; ".join(verdicts))

    if not args.no_compile:
        ct = compile_times()
        print("\nnumba first call: cold = fresh NUMBA_CACHE_DIR (compile), cached = same dir "
              "again (load); CPU seconds of the process (wall in brackets)")  # fmt: skip
        print(f"{'first call of':34s} {'cold CPU [s]':>18s} {'cached CPU [s]':>18s} "
              f"{'later call':>11s}")  # fmt: skip
        tot_c = tot_w = 0.0
        for name, cold in ct["cold"].items():
            warm = ct["cached"][name]
            later = f"{warm[2] * 1e6:9.1f}us" if len(warm) > 2 else ""
            print(f"{name:34s} {cold[1]:8.3f} ({cold[0]:6.2f}) {warm[1]:8.3f} ({warm[0]:6.2f}) "
                  f"{later:>11s}")  # fmt: skip
            if name.startswith(("forward", "link", "identification", "joint")):
                tot_c += cold[1]
                tot_w += warm[1]
        print(f"{'total first calls (kincal)':34s} {tot_c:8.3f} {'':8s} {tot_w:8.3f}")
        print("\nnumba cold compile per kernel (fresh NUMBA_CACHE_DIR, called in this order; "
              "CPU seconds; 0 = compiled already by an earlier row)")  # fmt: skip
        for name, cpu in ct["kernels"].items():
            print(f"  {name:38s} {cpu:8.3f}")
        print(f"  {'total':38s} {sum(ct['kernels'].values()):8.3f}")
        calibrate = [k for k in ct["kernels"] if k.startswith("chain_range")]
        calibrate += ["_accumulate.split_weighted_rows", "_accumulate.deleted_residuals"]
        # a cold ``kincal calibrate`` of poses with orientation compiles chain_range,
        # split_weighted_rows and deleted_residuals (bench_startup: 3 kernels cached)
        print(f"  {'of it, what a cold calibrate compiles':38s} "
              f"{sum(ct['kernels'][k] for k in calibrate):8.3f}")  # fmt: skip
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
