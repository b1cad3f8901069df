"""Benchmark: Monte Carlo evaluation of paper Table 2 over K virtual ARIAs on one core.

Per robot: the virtual robot (manufacturing errors, fixture error on the slots), inverse
kinematics of the 10 slots on the true robot, identification with each method (OPT1 and OPT2
started from the OLS solution where it solves their problem), and validation of NOM and the
calibrated models on the fixture poses and 1,200 held-out poses (200 in the working region,
1,000 over the workspace: the defaults of ``kincal design evaluate``).

Prints the wall time and the CPU time (user + sys of this process and its workers, from
``resource.getrusage``: on a shared machine the CPU time is the number to compare), and the
CPU time of each stage summed over the robots (``DesignEvaluation.config["stage_cpu_s"]``).
Target (issue 15): K = 1,000 with the three methods in < 20 s of CPU on one core.

    benchmarks/run.sh                      # or
    .venv/bin/python benchmarks/bench_design.py --robots 1000
    .venv/bin/python benchmarks/bench_design.py --robots 200 --methods ols --cold
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

from kincal.fixture import aria_table2, evaluate_design  # noqa: E402
from kincal.robots import aria  # noqa: E402

TARGET_S = 20.0


def _cpu() -> float:
    """User + sys CPU time [s] of this process and of its waited-for children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _load() -> str:
    """The 1-minute load average (other jobs on the cores inflate wall and CPU times)."""
    return f"{os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "n/a"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--methods", default="ols,opt1,opt2")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--region-poses", type=int, default=200)
    ap.add_argument("--workspace-poses", type=int, default=1000)
    ap.add_argument("--cold", action="store_true", help="start OPT1 / OPT2 from the nominal model")
    ap.add_argument("--target-s", type=float, default=TARGET_S,
                    help="FAIL above this CPU time (three methods, 1 job, K >= 1000)")  # fmt: skip
    args = ap.parse_args(argv)
    methods = tuple(m.strip().lower() for m in args.methods.split(",") if m.strip())
    robot, design = aria(), aria_table2()
    evaluate_design(design, robot, robots=2, methods=methods, region_poses=10, workspace_poses=10)
    load0 = _load()
    c0, t0 = _cpu(), time.perf_counter()
    ev = evaluate_design(design, robot, robots=args.robots, seed=args.seed, methods=methods,
                         region_poses=args.region_poses, workspace_poses=args.workspace_poses,
                         jobs=args.jobs, warm_start=not args.cold)  # fmt: skip
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    print(f"Table 2, K = {args.robots} virtual ARIAs, methods {', '.join(methods)}"
          f"{' (cold starts)' if args.cold else ''}, jobs {args.jobs}: wall {wall:.2f} s, "
          f"CPU {cpu:.2f} s ({1e3 * cpu / args.robots:.2f} ms per robot); load average "
          f"{load0} before, {_load()} after")  # fmt: skip
    stages = ev.config["stage_cpu_s"]
    total = sum(stages.values())
    print(f"CPU per stage (summed over robots and workers, {total:.2f} s):")
    for name, sec in stages.items():
        print(f"  {name:16s} {sec:8.2f} s  {100 * sec / total:5.1f} %  "
              f"{1e3 * sec / args.robots:7.2f} ms per robot")  # fmt: skip
    for meth in ev.methods:
        for s in ev.sets:
            st = ev.summary[meth][s]
            print(f"  {meth.upper():5s} {s:9s} position median {st['position_median'] * 1e3:8.4f} mm"
                  f"  P95 {st['position_p95'] * 1e3:8.4f} mm   rotation median "
                  f"{math.degrees(st['rotation_median']):7.4f} deg  P95 "
                  f"{math.degrees(st['rotation_p95']):7.4f} deg")  # fmt: skip
    full = set(methods) == {"ols", "opt1", "opt2"}
    if full and args.jobs == 1 and args.robots >= 1000:
        verdict = "PASS" if cpu <= args.target_s else "FAIL"
        print(f"{verdict}: CPU {cpu:.1f} s, target < {args.target_s:.0f} s (wall {wall:.1f} s)")
        if verdict == "FAIL":
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
