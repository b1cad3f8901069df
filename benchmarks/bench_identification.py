"""Benchmark: time to calibrate ARIA (the 24 parameters of paper sec. 3.1 / 5.2) with each
identification method (paper sec. 4.1.3: OLS, OPT1, OPT2) from 10, 100 and 10,000 poses,
single thread.

The 10 poses are the fixture slots of paper Table 2 reached on a virtual ARIA (up to
5 mm / 5 deg off nominal); larger sets add random joint vectors within the limits. Every
pose carries Gaussian noise at the declared sigmas (0.1 mm, 0.05 deg). The time is the wall
clock of one ``identify(aria(), data, method)`` call (identifiability analysis, solve,
uncertainty, outlier test): the median of several runs after a warm-up that loads the numba
kernels.

Targets (OLS and OPT2): < 20 ms for 10 poses, < 1 s for 10,000 poses. OPT1 (bounded trust-region
reflective, the role of the paper's fmincon) has no target; at 10,000 poses it runs in a child process and is
skipped if it takes longer than a minute.

    benchmarks/run.sh                                   # or
    .venv/bin/python benchmarks/bench_identification.py [--sizes 10,100,10000] [--seed 0]
"""

from __future__ import annotations

import os

# single thread: before numpy (and numba) are imported
for _v in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import multiprocessing as mp  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from multiprocessing.connection import Connection  # noqa: E402

import numpy as np  # noqa: E402

from kincal.dataset import Dataset  # noqa: E402
from kincal.fixture import aria_table2, reach  # noqa: E402
from kincal.identification import METHODS, identify  # noqa: E402
from kincal.model import Robot  # noqa: E402
from kincal.robots import aria  # noqa: E402
from kincal.spatial import exp_so3  # noqa: E402

SIGMA_POS = 1e-4  # m
SIGMA_ROT = float(np.deg2rad(0.05))  # rad
#: target [s] per (method, poses); methods/sizes not listed have no target
TARGETS: dict[tuple[str, int], float] = {
    ("ols", 10): 0.020,
    ("opt2", 10): 0.020,
    ("ols", 10_000): 1.0,
    ("opt2", 10_000): 1.0,
}
OPT1_LIMIT_S = 60.0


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


def time_identify(model: Robot, ds: Dataset, method: str, repeats: int) -> tuple[float, str, int]:
    """Median wall time [s] of ``repeats`` calls, the status and iterations of the last."""
    times = []
    res = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = identify(model, ds, method)  # type: ignore[arg-type]
        times.append(time.perf_counter() - t0)
    assert res is not None
    return statistics.median(times), res.status, res.iterations


def _child(conn: Connection, model: Robot, ds: Dataset, method: str) -> None:
    conn.send(time_identify(model, ds, method, 1))
    conn.close()


def time_in_child(
    model: Robot, ds: Dataset, method: str, limit_s: float
) -> tuple[float, str, int] | None:
    """As :func:`time_identify` (one run) in a child process; None if over ``limit_s``."""
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, model, ds, method), daemon=True)
    proc.start()
    child.close()
    if parent.poll(limit_s):
        out = parent.recv()
        proc.join()
        return out  # type: ignore[no-any-return]
    proc.terminate()
    proc.join()
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", default="10,100,10000", help="comma-separated pose counts")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if any(n < 10 for n in sizes):
        ap.error("--sizes: at least 10 poses (the Table 2 slots)")
    rng = np.random.default_rng(args.seed)
    true = virtual_aria(rng)
    model = aria()
    data = {n: make_data(true, n, rng) for n in sizes}

    t0 = time.perf_counter()
    for m in methods:  # warm-up: numba kernels (compile or cache load), scipy imports
        identify(model, data[min(sizes)], m)  # type: ignore[arg-type]
    warm = time.perf_counter() - t0

    print(f"identify(aria(), data, method): {len(model.identified_names)} parameters, "
          f"single thread, median wall time; warm-up {warm:.2f} s not included")  # fmt: skip
    print(f"{'poses':>7} {'method':>6} {'time':>11} {'runs':>4} {'iter':>5} "
          f"{'status':<15} {'target':>8}  result")  # fmt: skip
    failed = False
    notes = []
    for n in sizes:
        repeats = 20 if n <= 100 else 3
        for m in methods:
            if m == "opt1" and n >= 10_000:
                out = time_in_child(model, data[n], m, OPT1_LIMIT_S)
                runs = 1
                if out is None:
                    print(f"{n:>7} {m.upper():>6} {'> 60 s':>11} {runs:>4} {'':>5} "
                          f"{'skipped':<15} {'-':>8}  SKIP")  # fmt: skip
                    notes.append(f"OPT1 at {n} poses skipped: longer than {OPT1_LIMIT_S:.0f} s")
                    continue
            else:
                out = time_identify(model, data[n], m, repeats)
                runs = repeats
            dt, status, its = out
            target = TARGETS.get((m, n))
            if status != "converged":
                verdict = "FAIL (not converged)"
                failed = True
            elif target is None:
                verdict = "-"
            elif dt < target:
                verdict = "PASS"
            else:
                verdict = "FAIL"
                failed = True
            tgt = (
                "-"
                if target is None
                else f"< {target * 1e3:.0f} ms"
                if target < 1
                else f"< {target:.0f} s"
            )
            shown = f"{dt * 1e3:.1f} ms" if dt < 1 else f"{dt:.2f} s"
            print(f"{n:>7} {m.upper():>6} {shown:>11} {runs:>4} {its:>5} {status:<15} "
                  f"{tgt:>8}  {verdict}")  # fmt: skip
    for s in notes:
        print(s)
    print("targets apply to OLS and OPT2; OPT1 (bounded TRF) has none")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
