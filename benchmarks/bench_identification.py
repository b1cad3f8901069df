"""Benchmark: time and peak memory to calibrate ARIA (the 24 parameters of paper sec. 3.1 / 5.2)
with each identification method (paper sec. 4.1.3: OLS, OPT1, OPT2), single thread, and the
scaling of OLS's time with the number of poses.

The first 10 poses are the fixture slots of paper Table 2 reached on a virtual ARIA (up to
5 mm / 5 deg off nominal); larger sets add random joint vectors within the limits. Every
pose carries Gaussian noise at the declared sigmas (0.1 mm, 0.05 deg). The time is the wall
clock of one ``identify(aria(), data, method)`` call (identifiability analysis, solve,
uncertainty, outlier test): the median of several runs after a warm-up that loads the numba
kernels.

Each (size, method) runs in its own child process, so that its peak memory is its own: the
child builds the data, warms up on 100 poses, reads its resident set (``VmRSS``), resets the
peak (``/proc/self/clear_refs``, Linux) and reports the peak (``VmHWM``) of the timed calls
above that level ("above the data": the data set and the loaded libraries are not counted).
Where ``clear_refs`` is not writable the peak is ``ru_maxrss`` minus the resident set before
the calls, an upper bound.

A reference on the same problem (same data, start and weights): the plain numpy/scipy
fit one would write without kincal, ``scipy.optimize.least_squares(method="lm")`` (MINPACK)
with its own finite-difference Jacobian on residuals from a numpy ``(N, 4, 4)`` matmul chain
and ``scipy.spatial.transform.Rotation`` (checked against kincal's poses to 1e-12), run once
per size up to :data:`REFERENCE_MAX` poses; the table gives its CPU time over kincal OLS's.

Targets (issue 15), by CPU time (the machine is shared: the wall clock measures the
neighbours; both are printed): OLS at 100,000 poses < 1 s and < 300 MB above the data; at
1,000,000 poses < 10 s; OLS time linear in the poses (exponent of a log-log fit <= 1.05 over
the sizes of 1,000 poses and up); OPT1 and OPT2 within 2x of OLS at each size of 10,000
poses and up; plus the earlier ones (OLS and OPT2 < 20 ms for 10 poses). The default sizes
are 1,000 to 100,000 poses; ``--large`` adds 1,000,000 (about 10 s per method and run).

    benchmarks/run.sh                                   # or
    .venv/bin/python benchmarks/bench_identification.py [--sizes 10,1000,10000,100000]
                                                        [--large] [--methods ols,opt1,opt2]
                                                        [--no-reference]
"""

from __future__ import annotations

import os

# single thread: before numpy (and numba) are imported
for _v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from kincal.dataset import Dataset  # noqa: E402
from kincal.fixture import aria_table2, reach  # noqa: E402
from kincal.identification import METHODS, identify  # noqa: E402
from kincal.kinematics import forward_kinematics  # noqa: E402
from kincal.model import Robot  # noqa: E402
from kincal.robots import aria  # noqa: E402
from kincal.spatial import exp_so3  # noqa: E402

SIGMA_POS = 1e-4  # m
SIGMA_ROT = float(np.deg2rad(0.05))  # rad
#: time targets [s] per (method, poses); methods/sizes not listed have no time target
TARGETS: dict[tuple[str, int], float] = {
    ("ols", 10): 0.020,
    ("opt2", 10): 0.020,
    ("ols", 100_000): 1.0,
    ("ols", 1_000_000): 10.0,
}
#: peak memory targets above the data [MB] per (method, poses)
MEMORY_TARGETS: dict[tuple[str, int], float] = {("ols", 100_000): 300.0}
#: OPT1 and OPT2 within this factor of OLS's time, from this many poses up
RATIO_TARGET, RATIO_FROM = 2.0, 10_000
#: OLS scaling exponent at most this, fitted over the sizes from EXPONENT_FROM poses
EXPONENT_TARGET, EXPONENT_FROM = 1.05, 1_000
#: a child run slower than this is stopped and reported as skipped
CHILD_LIMIT_S = 600.0
#: the plain numpy/scipy reference runs up to this many poses (its finite differences cost
#: 25 evaluations of a numpy FK per Jacobian)
REFERENCE_MAX = 100_000


def virtual_aria(rng: np.random.Generator) -> Robot:
    """ARIA with every identified parameter perturbed uniformly by up to 5 mm / 5 deg."""
    r = aria()
    p = r.parameters.copy()
    mask = r.identify_mask
    span = np.where(r.is_length, 5e-3, np.deg2rad(5.0))
    p[mask] += rng.uniform(-1.0, 1.0, size=int(mask.sum())) * span[mask]
    return r.with_parameters(p)


def make_data(true: Robot, n: int, rng: np.random.Generator) -> Dataset:
    """Table 2 slots plus ``n - 10`` random joint vectors (within limits, |q| <= pi), noisy."""
    ik = reach(true, aria_table2())
    if not ik.all_success:
        raise RuntimeError("Table 2 not reachable on the virtual ARIA")
    q = ik.q[:n]
    if n > len(q):
        lo = np.maximum(true.limits[:, 0], -np.pi)
        hi = np.minimum(true.limits[:, 1], np.pi)
        q = np.vstack([q, rng.uniform(lo, hi, size=(n - len(q), true.n_joints))])
    clean = Dataset.simulate(true, q)
    T = clean.T.copy()
    T[:, :3, 3] += rng.normal(0.0, SIGMA_POS, (n, 3))
    T[:, :3, :3] = exp_so3(rng.normal(0.0, SIGMA_ROT, (n, 3))) @ T[:, :3, :3]
    return Dataset(q=q, T=T)


def numpy_fk(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Tool poses by a plain numpy chain of ``(N, 4, 4)`` products (paper eq. 6-8):
    ``T_base_0 prod_i Rz(theta_i (+ q_i)) Tz(d_i (+ q_i)) Tx(a_i) Rx(alpha_i) Ry(beta_i) T_n_tool``."""
    N = q.shape[0]
    T = np.broadcast_to(robot.T_base_0, (N, 4, 4)).copy()
    for i, (theta, d, a, alpha, beta) in enumerate(robot.links):
        rev = bool(robot.revolute[i])
        phi = theta + (q[:, i] if rev else 0.0)
        dz = d + (0.0 if rev else q[:, i])
        c, s = np.cos(phi), np.sin(phi)
        A = np.zeros((N, 4, 4))
        A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1] = c, -s, s, c
        A[:, 2, 2] = A[:, 3, 3] = 1.0
        A[:, 2, 3] = dz
        ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
        K = np.array([[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1.0]]) @ np.array(
            [[cb, 0, sb, 0], [0, 1, 0, 0], [-sb, 0, cb, 0], [0, 0, 0, 1.0]])  # fmt: skip
        T = T @ A @ K
    return T @ robot.T_n_tool  # type: ignore[no-any-return]


def reference_fit(model: Robot, ds: Dataset) -> tuple[float, float, int]:
    """The plain numpy/scipy fit of the same problem: MINPACK Levenberg-Marquardt with
    finite differences on numpy residuals; returns (CPU time [s], cost, evaluations)."""
    mask = model.identify_mask
    w = np.array([1 / SIGMA_POS] * 3 + [1 / SIGMA_ROT] * 3)

    def residuals(x: np.ndarray) -> np.ndarray:
        p = model.parameters.copy()
        p[mask] = x
        Tk = numpy_fk(model.with_parameters(p), ds.q)
        dp = ds.T[:, :3, 3] - Tk[:, :3, 3]
        dr = Rotation.from_matrix(ds.T[:, :3, :3] @ np.swapaxes(Tk[:, :3, :3], 1, 2)).as_rotvec()
        return (np.hstack([dp, dr]) * w).ravel()

    assert np.allclose(numpy_fk(model, ds.q), forward_kinematics(model, ds.q), rtol=0, atol=1e-12)
    c0 = time.process_time()
    res = least_squares(residuals, model.parameters[mask], method="lm", x_scale="jac",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)  # fmt: skip
    return time.process_time() - c0, float(res.fun @ res.fun), int(res.nfev)


def _status_kb(field: str) -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return float(line.split()[1])
    except OSError:
        return None
    return None


def _reset_peak() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def child(n: int, method: str, seed: int, repeats: int) -> dict[str, object]:
    """One (size, method) measurement in this process: median time, peak RSS above the data
    (method ``"reference"``: the plain numpy/scipy fit, once)."""
    rng = np.random.default_rng(seed)
    true = virtual_aria(rng)
    model = aria()
    ds = make_data(true, n, rng)
    if method == "reference":
        cpu, cost, nfev = reference_fit(model, ds)
        return {"cpu_s": cpu, "cost": cost, "nfev": nfev}
    identify(model, make_data(true, 100, np.random.default_rng(seed + 1)), method)  # warm-up
    base_kb = _status_kb("VmRSS") or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    exact = _reset_peak()
    times, cpu = [], []
    res = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = identify(model, ds, method)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    assert res is not None
    peak_kb = (_status_kb("VmHWM") if exact else None) or float(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    )
    return {
        "time_s": statistics.median(times),
        "cpu_s": statistics.median(cpu),
        "runs": repeats,
        "peak_mb": max(peak_kb - base_kb, 0.0) / 1024.0,
        "peak_exact": exact,
        "status": res.status,
        "iterations": res.iterations,
        "cost": res.cost,
    }


def run_child(n: int, method: str, seed: int, repeats: int = 0) -> dict[str, object] | None:
    """:func:`child` in a fresh interpreter; None if it fails or exceeds the limit."""
    repeats = repeats or (9 if n <= 100 else 5 if n <= 10_000 else 3 if n <= 100_000 else 1)
    cmd = [sys.executable, __file__, "--child", f"{n},{method},{seed},{repeats}"]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=CHILD_LIMIT_S, check=True)
    except (subprocess.TimeoutExpired, subprocess.CalledProcessError) as exc:
        print(f"  {n} {method}: child failed: {exc}", file=sys.stderr)
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def fitted_exponent(sizes: list[int], times: list[float]) -> float:
    """Slope of log(time) against log(poses), least squares."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])


def _fmt(t: float) -> str:
    return f"{t * 1e3:.1f} ms" if t < 1 else f"{t:.2f} s"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default="10,1000,10000,100000", help="comma-separated pose counts")
    ap.add_argument("--large", action="store_true", help="add 1,000,000 poses")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--no-reference", action="store_true", help="skip the numpy/scipy LM")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=0, help="timed runs per size (default 9..1)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        n, method, seed, repeats = args.child.split(",")
        print(json.dumps(child(int(n), method, int(seed), int(repeats))))
        return 0
    sizes = sorted({int(s) for s in args.sizes.split(",") if s.strip()} | (
        {1_000_000} if args.large else set()))  # fmt: skip
    methods = [m.strip().lower() for m in args.methods.split(",") if m.strip()]
    if any(n < 10 for n in sizes):
        ap.error("--sizes: at least 10 poses (the Table 2 slots)")

    print(f"identify(aria(), data, method): {len(aria().identified_names)} parameters, single "
          "thread, median CPU time (and wall time) after a warm-up; peak RSS above the data; "
          "verdicts by CPU time (shared machine)")  # fmt: skip
    print(f"{'poses':>8} {'method':>6} {'cpu':>10} {'wall':>10} {'runs':>4} {'iter':>5} "
          f"{'peak MB':>8} {'status':<15} {'target':>22}  result")  # fmt: skip
    failed = False
    results: dict[tuple[int, str], dict[str, object]] = {}
    for n in sizes:
        for m in methods:
            out = run_child(n, m, args.seed, args.repeats)
            if out is None:
                print(f"{n:>8} {m.upper():>6} {'-':>10} {'':>10} {'':>4} {'':>5} {'':>8} "
                      f"{'skipped':<15}")  # fmt: skip
                failed = True
                continue
            results[(n, m)] = out
            cpu, wall = float(out["cpu_s"]), float(out["time_s"])  # type: ignore[arg-type]
            peak = float(out["peak_mb"])  # type: ignore[arg-type]
            checks, tgt = [], []
            if (m, n) in TARGETS:
                checks.append(cpu < TARGETS[(m, n)])
                tgt.append(f"<{TARGETS[(m, n)]:g} s")
            if (m, n) in MEMORY_TARGETS:
                checks.append(peak < MEMORY_TARGETS[(m, n)])
                tgt.append(f"<{MEMORY_TARGETS[(m, n)]:g} MB")
            if m != "ols" and n >= RATIO_FROM and (n, "ols") in results:
                ratio = cpu / float(results[(n, "ols")]["cpu_s"])  # type: ignore[arg-type]
                checks.append(ratio <= RATIO_TARGET)
                tgt.append(f"{ratio:.2f}x OLS")
            if out["status"] != "converged":
                verdict = "FAIL (not converged)"
                failed = True
            elif not checks:
                verdict = "-"
            elif all(checks):
                verdict = "PASS"
            else:
                verdict = "FAIL"
                failed = True
            print(f"{n:>8} {m.upper():>6} {_fmt(cpu):>10} {_fmt(wall):>10} {out['runs']:>4} "
                  f"{out['iterations']:>5} {peak:>8.1f} {out['status']:<15} "
                  f"{' '.join(tgt) or '-':>22}  {verdict}", flush=True)  # fmt: skip
        if not args.no_reference and n <= REFERENCE_MAX and (n, "ols") in results:
            ref = run_child(n, "reference", args.seed, 1)
            if ref is not None:
                results[(n, "reference")] = ref
                ols = results[(n, "ols")]
                ratio = float(ref["cpu_s"]) / float(ols["cpu_s"])  # type: ignore[arg-type]
                rel = abs(float(ref["cost"]) - float(ols["cost"])) / float(ols["cost"])  # type: ignore[arg-type]
                print(f"{n:>8} {'ref':>6} {_fmt(float(ref['cpu_s'])):>10} {'':>10} {1:>4} "  # type: ignore[arg-type]
                      f"{ref['nfev']:>5} {'':>8} {'numpy/scipy LM':<15} "
                      f"{f'{ratio:.1f}x kincal OLS':>22}  cost within {rel:.1e}", flush=True)  # fmt: skip

    print()
    print("summary (CPU time)")
    for m in methods:
        pts = [(n, float(results[(n, m)]["cpu_s"])) for n in sizes  # type: ignore[arg-type]
               if n >= EXPONENT_FROM and (n, m) in results]  # fmt: skip
        if len(pts) >= 2:
            e = fitted_exponent([p[0] for p in pts], [p[1] for p in pts])
            ok = e <= EXPONENT_TARGET if m == "ols" else True
            failed |= not ok
            note = (
                f": target <= {EXPONENT_TARGET}: {'PASS' if ok else 'FAIL'}" if m == "ols" else ""
            )
            print(
                f"  {m.upper()} CPU time ~ poses^{e:.3f} over {pts[0][0]}..{pts[-1][0]} poses{note}"
            )
    for n in sizes:
        if (n, "ols") not in results or n < 100_000:
            continue
        print(f"  peak RSS above the data at {n} poses: "
              + ", ".join(f"{m.upper()} {float(results[(n, m)]['peak_mb']):.1f} MB"  # type: ignore[arg-type]
                          for m in methods if (n, m) in results))  # fmt: skip
    for n in sizes:
        if (n, "ols") not in results:
            continue
        ols = float(results[(n, "ols")]["cpu_s"])  # type: ignore[arg-type]
        parts = [f"{m.upper()}/OLS {float(results[(n, m)]['cpu_s']) / ols:.2f}"  # type: ignore[arg-type]
                 for m in methods if m != "ols" and (n, m) in results]  # fmt: skip
        if (n, "reference") in results:
            ref = float(results[(n, "reference")]["cpu_s"])  # type: ignore[arg-type]
            parts.append(f"numpy/scipy LM / OLS {ref / ols:.1f}")
        if parts:
            print(f"  {n:>8} poses: " + ", ".join(parts))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
