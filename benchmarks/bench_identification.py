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

Targets (issue 15): OLS at 100,000 poses < 1 s and < 300 MB above the data; at 1,000,000
poses < 10 s; OLS time linear in the poses (exponent of a log-log fit <= 1.05 over the
sizes of 1,000 poses and up); OPT1 and OPT2 within 2x of OLS at each size of 10,000 poses
and up; plus the earlier ones (OLS and OPT2 < 20 ms for 10 poses). The default sizes stop at
100,000 poses; add 1,000,000 with ``--large`` (about a minute per method).

    benchmarks/run.sh                                   # or
    .venv/bin/python benchmarks/bench_identification.py [--sizes 10,1000,10000,100000]
                                                        [--large] [--methods ols,opt1,opt2]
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

from kincal.dataset import Dataset  # noqa: E402
from kincal.fixture import aria_table2, reach  # noqa: E402
from kincal.identification import METHODS, identify  # noqa: E402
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
    """One (size, method) measurement in this process: median time, peak RSS above the data."""
    rng = np.random.default_rng(seed)
    true = virtual_aria(rng)
    model = aria()
    ds = make_data(true, n, rng)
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default="10,1000,10000,100000", help="comma-separated pose counts")
    ap.add_argument("--large", action="store_true", help="add 1,000,000 poses")
    ap.add_argument("--methods", default=",".join(METHODS))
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
          "thread, median wall time (and CPU time of the process) after a warm-up; peak RSS "
          "above the data")  # fmt: skip
    print(f"{'poses':>8} {'method':>6} {'time':>10} {'cpu':>10} {'runs':>4} {'iter':>5} "
          f"{'peak MB':>8} {'status':<15} {'target':>16}  result")  # fmt: skip
    failed = False
    results: dict[tuple[int, str], dict[str, object]] = {}
    for n in sizes:
        for m in methods:
            out = run_child(n, m, args.seed, args.repeats)
            if out is None:
                print(f"{n:>8} {m.upper():>6} {'-':>10} {'':>4} {'':>5} {'':>8} {'skipped':<15}")
                failed = True
                continue
            results[(n, m)] = out
            dt, peak = float(out["time_s"]), float(out["peak_mb"])  # type: ignore[arg-type]
            checks, tgt = [], []
            if (m, n) in TARGETS:
                checks.append(dt < TARGETS[(m, n)])
                tgt.append(f"<{TARGETS[(m, n)]:g} s")
            if (m, n) in MEMORY_TARGETS:
                checks.append(peak < MEMORY_TARGETS[(m, n)])
                tgt.append(f"<{MEMORY_TARGETS[(m, n)]:g} MB")
            if m != "ols" and n >= RATIO_FROM and (n, "ols") in results:
                # by CPU time: on a shared machine the wall clock measures the neighbours
                ols_cpu = float(results[(n, "ols")]["cpu_s"])  # type: ignore[arg-type]
                ratio = float(out["cpu_s"]) / ols_cpu  # type: ignore[arg-type]
                checks.append(ratio <= RATIO_TARGET)
                tgt.append(f"{ratio:.2f}x OLS cpu")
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
            shown = f"{dt * 1e3:.1f} ms" if dt < 1 else f"{dt:.2f} s"
            c = float(out["cpu_s"])  # type: ignore[arg-type]
            shown += f" {c * 1e3:.1f} ms" if c < 1 else f" {c:.2f} s"
            print(f"{n:>8} {m.upper():>6} {shown:>21} {out['runs']:>4} {out['iterations']:>5} "
                  f"{peak:>8.1f} {out['status']:<15} {' '.join(tgt) or '-':>16}  {verdict}",
                  flush=True)  # fmt: skip
    for m in methods:
        pts = [(n, float(results[(n, m)]["time_s"])) for n in sizes  # type: ignore[arg-type]
               if n >= EXPONENT_FROM and (n, m) in results]  # fmt: skip
        if len(pts) >= 2:
            e = fitted_exponent([p[0] for p in pts], [p[1] for p in pts])
            ok = e <= EXPONENT_TARGET if m == "ols" else True
            failed |= not ok
            note = f"target <= {EXPONENT_TARGET}: {'PASS' if ok else 'FAIL'}" if m == "ols" else ""
            print(f"{m.upper()} time ~ poses^{e:.3f} over {pts[0][0]}..{pts[-1][0]} poses {note}")
        pts_c = [(n, float(results[(n, m)]["cpu_s"])) for n, _ in pts]  # type: ignore[arg-type]
        e_c = fitted_exponent([p[0] for p in pts_c], [p[1] for p in pts_c])
        print(
            f"{m.upper()} CPU time ~ poses^{e_c:.3f} (the wall clock is shared on a loaded machine)"
        )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
