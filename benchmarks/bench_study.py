"""Wall time of ``kincal study`` with its defaults, and its reproducibility.

Runs the command line ``kincal study --out-dir DIR`` (defaults: seed 2024, non-geometric
errors on, 16 Monte Carlo robots, 2 processes: the command's and one worker) ``--repeats`` times in a subprocess,
each into a fresh directory, and reports:

* the wall time (target, issue 15: < 10 s) and the CPU time of each run: user + sys of the
  command from ``resource.getrusage``, with only those worker processes the command reaps
  itself (loky's workers may outlive it and are then not counted: the breakdown run below
  gives the whole CPU time of the study on one core);
* the CPU time of each stage, from one more run in this process with ``--jobs 1`` whose
  stage functions are wrapped by timers (inclusive times: the identification inside the
  Monte Carlo robots is also counted in their line; skip it with ``--no-breakdown``);
* whether ``study.json`` is byte-identical across the runs (it must be: exit status 1 if not,
  or if the command fails);
* the key numbers of the report: the largest position / orientation error in the working
  region per acquisition method (OLS), over the whole workspace, the Monte Carlo medians
  and the simulated experiment's reduction factor.

Run ``benchmarks/run.sh`` or ``.venv/bin/python benchmarks/bench_study.py [--repeats R]
[-- extra kincal study options]``. A missed time target prints FAIL (exit status 0).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_S = 10.0


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _self_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


#: (module, attribute, label) of the stages timed by the breakdown run, outermost first
_STAGES = (
    ("kincal.study", "_design_task", "designs (eq. 18 poses, clustering: 2 tasks)"),
    ("kincal.study", "optimize_poses", "  eq. 18 pose optimisation (multistart)"),
    ("kincal.study", "cluster_design", "  workspace clustering"),
    ("kincal.fixture.clustering", "exchange_poses", "    exchange algorithm"),
    ("kincal.fixture.clustering", "check_reachability", "    reachability (IK, 10 robots)"),
    ("kincal.study", "validation_configurations", "validation poses"),
    ("kincal.study", "_tolerance", "tolerance study (Table 2 slots)"),
    ("kincal.study", "_scenario", "scenarios (geometric, non-geometric)"),
    ("kincal.study", "_experiment", "simulated experiment"),
    ("kincal.study", "_mc_robot", "Monte Carlo robots"),
    ("kincal.study", "_acquire", "acquisitions, all (IK / measurement)"),
    ("kincal.study", "identify", "identification, all (OLS, OPT1, OPT2)"),
    ("kincal.study", "run_study", "study total"),
    ("kincal.report", "write_report", "report (JSON, figures, HTML)"),
)


def _breakdown(out: Path, extra: list[str]) -> None:
    """Run ``kincal study --jobs 1`` in this process with timers on the stages; print them."""
    import importlib

    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from kincal.cli import app

    cpu: dict[str, float] = {}
    for mod_name, attr, label in _STAGES:
        mod = importlib.import_module(mod_name)
        fn = getattr(mod, attr)

        @functools.wraps(fn)
        def timed(*a: object, _fn=fn, _label=label, **k: object) -> object:  # type: ignore[no-untyped-def]
            c0 = time.process_time()
            try:
                return _fn(*a, **k)
            finally:
                cpu[_label] = cpu.get(_label, 0.0) + time.process_time() - c0

        setattr(mod, attr, timed)
    c0, t0 = _self_cpu(), time.perf_counter()
    try:
        app(["study", "--jobs", "1", "--out-dir", str(out), *extra])
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise
    cpu_all, wall = _self_cpu() - c0, time.perf_counter() - t0
    print(f"breakdown run (--jobs 1, in process): wall {wall:.1f} s, CPU {cpu_all:.1f} s")
    for _, _, label in _STAGES:
        if label in cpu:
            print(f"  {label:44s} {cpu[label]:7.2f} s CPU  {100 * cpu[label] / cpu_all:5.1f} %")


def _command() -> list[str]:
    exe = Path(sys.executable).with_name("kincal")
    if exe.is_file():
        return [str(exe)]
    return [sys.executable, "-c", "from kincal.cli import main; main()"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="runs (>= 2 checks reproducibility)")
    ap.add_argument("--no-breakdown", action="store_true", help="skip the per-stage run")
    ap.add_argument("extra", nargs="*", help="extra options for kincal study (after --)")
    args = ap.parse_args()
    env = {**os.environ, "MPLBACKEND": "Agg"}
    root = Path(tempfile.mkdtemp(prefix="bench_study_"))
    times: list[float] = []
    texts: list[bytes] = []
    try:
        for k in range(max(1, args.repeats)):
            out = root / f"run{k}"
            cmd = [*_command(), "study", "--out-dir", str(out), *args.extra]
            t0, c0 = time.perf_counter(), _children_cpu()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            dt, cpu = time.perf_counter() - t0, _children_cpu() - c0
            if proc.returncode != 0:
                print(proc.stdout[-3000:])
                print(proc.stderr[-3000:], file=sys.stderr)
                print(f"FAILED: kincal study exited {proc.returncode}")
                return 1
            times.append(dt)
            texts.append((out / "study.json").read_bytes())
            print(
                f"run {k + 1}: wall {dt:6.1f} s, CPU {cpu:6.1f} s, load average "
                f"{os.getloadavg()[0]:.2f} after  "
                f"({'PASS' if dt < TARGET_S else 'FAIL'}: target < {TARGET_S:.0f} s wall, "
                f"{os.cpu_count()} cores)"
            )
        doc = json.loads(texts[0])
        same = all(t == texts[0] for t in texts)
        print(f"study.json identical across {len(texts)} runs: {'yes' if same else 'NO'}")
        v = doc["verdict"]
        print(
            f"requirement: {v['requirement_position_mm']:.3g} mm, "
            f"{v['requirement_orientation_deg']:.3g} deg; scenario {v['scenario']}"
        )
        scen = doc["scenarios"][v["scenario"]]["acquisitions"]
        print(
            f"{'acquisition':12s} {'region pos max':>15s} {'region rot max':>15s} "
            f"{'region pos RMS':>15s} {'workspace pos max':>18s}"
        )
        for acq, a in scen.items():
            st = a["methods"]["ols"]["validation"]
            print(
                f"{acq:12s} {st['region']['position_mm']['norm_max']:12.3f} mm "
                f"{st['region']['orientation_deg']['norm_max']:11.3f} deg "
                f"{st['region']['position_mm']['norm_rms']:12.3f} mm "
                f"{st['workspace']['position_mm']['norm_max']:15.3f} mm"
            )
        print(
            f"geometric case, largest calibrated error: "
            f"{v['geometric_max_position_error_mm']:.2g} mm"
        )
        mc = doc["montecarlo"]
        if mc is not None:
            parts = [
                f"{a} {mc['summary']['region'][a]['ols']['position_max_mm']['median']:.3f} mm"
                for a in scen
            ]
            print(f"Monte Carlo ({mc['robots']} robots), median region max: " + ", ".join(parts))
        ex = doc["experiment"]
        if ex is not None:
            r = ex["reduction"]["ols"]
            after = ex["methods"]["ols"]["measured"]
            print(
                f"experiment: after {after['position_mm']['norm_mean']:.3f} mm / "
                f"{after['orientation_deg']['norm_mean']:.3f} deg, reduction "
                f"{r['measured_position_mean_factor']:.0f}x / "
                f"{r['measured_orientation_mean_factor']:.0f}x (paper ~5x)"
            )
        print(f"wall time: best {min(times):.1f} s, mean {sum(times) / len(times):.1f} s")
        if not args.no_breakdown:
            os.environ.setdefault("MPLBACKEND", "Agg")
            _breakdown(root / "breakdown", list(args.extra))
        return 0 if same else 1
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
