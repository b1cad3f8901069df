"""Benchmark: ``design tolerance`` of paper Table 2 over K virtual ARIAs x 5 levels on one core.

Per robot: inverse kinematics of the 10 slots on the true robot, the linearised calibration of
every tolerance level (:mod:`kincal.fixture.tolerance`) and its largest error over 200 poses of
the working region; the first ``--check-robots`` robots are also calibrated in full at every
level (the linearisation check). Target: K = 1,000 x 5 levels in < 60 s on one core (CPU time
of the process, printed with the wall time).

    benchmarks/run.sh                      # or
    .venv/bin/python benchmarks/bench_tolerance.py --robots 1000
    .venv/bin/python benchmarks/bench_tolerance.py --robots 100 --method exact
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

from kincal.fixture import aria_table2  # noqa: E402
from kincal.fixture.tolerance import DEFAULT_LEVELS, tolerance_study  # noqa: E402
from kincal.robots import aria  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--robots", type=int, default=1000)
    ap.add_argument("--method", default="linear", choices=("linear", "exact"))
    ap.add_argument("--check-robots", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--target-s", type=float, default=60.0, help="fail above this (1 job)")
    args = ap.parse_args(argv)
    robot, design = aria(), aria_table2()
    tolerance_study(design, robot, robots=2, check_robots=1, region_poses=10, method=args.method)
    t0, c0 = time.perf_counter(), time.process_time()
    st = tolerance_study(design, robot, robots=args.robots, seed=args.seed, method=args.method,
                         check_robots=args.check_robots, jobs=args.jobs)  # fmt: skip
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    L = len(DEFAULT_LEVELS)
    print(f"Table 2, K = {args.robots} virtual ARIAs x {L} tolerance levels, method "
          f"{args.method}, {args.check_robots} robots checked, jobs {args.jobs}: {dt:.2f} s "
          f"wall, {cpu:.2f} s CPU ({1e3 * cpu / args.robots:.2f} ms CPU per robot)")  # fmt: skip
    for lv, s in zip(st.levels, st.summary, strict=True):
        print(f"  +-{lv.position * 1e3:5.3f} mm +-{math.degrees(lv.rotation):5.3f} deg: max "
              f"position median {s['position_median'] * 1e3:7.4f} mm P95 "
              f"{s['position_p95'] * 1e3:7.4f} mm, max rotation median "
              f"{math.degrees(s['rotation_median']):7.4f} deg P95 "
              f"{math.degrees(s['rotation_p95']):7.4f} deg, {100 * s['fraction_meeting']:5.1f} % "
              "meet")  # fmt: skip
    print(f"  {st.limit.sentence('the Table 2 fixture')}")
    c = st.check
    print(f"  linear vs exact on {c['robots']} robots: largest relative difference "
          f"{c.get('position_rel_diff', float('nan')):.3g} (position), "
          f"{c.get('rotation_rel_diff', float('nan')):.3g} (rotation)")  # fmt: skip
    # the target is one core's time: CPU time of this process (wall time on a shared, loaded
    # machine counts the other processes too)
    if args.jobs == 1 and args.robots >= 1000 and cpu > args.target_s:
        print(f"FAIL: {cpu:.1f} s CPU > target {args.target_s:.0f} s", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
