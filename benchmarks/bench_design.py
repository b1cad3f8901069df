"""Benchmark: Monte Carlo evaluation of paper Table 2 over K virtual ARIAs on one core.

Per robot: inverse kinematics of the 10 slots on the true robot, identification (OLS by
default), and validation of NOM and the calibrated model on 1,000 poses (200 in the working
region, 800 over the workspace). Target: K = 1,000 in < 30 s on one core with OLS.

    benchmarks/run.sh                      # or
    .venv/bin/python benchmarks/bench_design.py --robots 1000 --methods ols
    .venv/bin/python benchmarks/bench_design.py --robots 50 --methods ols,opt1,opt2
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

from kincal.fixture import aria_table2, evaluate_design  # noqa: E402
from kincal.robots import aria  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--methods", default="ols")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--target-s", type=float, default=30.0, help="fail above this (OLS, 1 job)")
    args = ap.parse_args(argv)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    robot, design = aria(), aria_table2()
    evaluate_design(design, robot, robots=2, methods=methods, region_poses=10, workspace_poses=10)
    t0 = time.perf_counter()
    ev = evaluate_design(design, robot, robots=args.robots, seed=args.seed, methods=methods,
                         region_poses=200, workspace_poses=800, jobs=args.jobs)  # fmt: skip
    dt = time.perf_counter() - t0
    print(f"Table 2, K = {args.robots} virtual ARIAs, methods {', '.join(methods)}, "
          f"jobs {args.jobs}: {dt:.2f} s ({1e3 * dt / args.robots:.2f} ms per robot)")  # fmt: skip
    for meth in ev.methods:
        for s in ev.sets:
            st = ev.summary[meth][s]
            print(f"  {meth.upper():5s} {s:9s} position median {st['position_median'] * 1e3:8.4f} mm"
                  f"  P95 {st['position_p95'] * 1e3:8.4f} mm   rotation median "
                  f"{math.degrees(st['rotation_median']):7.4f} deg  P95 "
                  f"{math.degrees(st['rotation_p95']):7.4f} deg")  # fmt: skip
    if methods == ("ols",) and args.jobs == 1 and args.robots >= 1000 and dt > args.target_s:
        print(f"FAIL: {dt:.1f} s > target {args.target_s:.0f} s", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
