"""Start-up and per-call cost of kincal: what a user waits for before any real work.

Measures, each command in a fresh interpreter (``sys.executable``, this tree's ``src`` first on
``PYTHONPATH``), wall time (``time.perf_counter`` around the child) and the child's CPU time
(user + system, from ``os.wait4``), in interleaved rounds (each round runs each command once,
so every row sees the same load); the median and the minimum over the rounds are printed:

* ``python -c pass``: the interpreter alone;
* ``import numpy, numba, scipy.optimize``: the dependencies a default ``kincal calibrate``
  needs (OPT1 and OPT2 run ``scipy.optimize.least_squares``), and the same plus the first call
  of one cached numba kernel (numba's one-time set-up): the floor under kincal's own cost
  (both with the garbage-collector settings of ``kincal.cli.main``);
* ``import kincal`` (it must load neither scipy nor numba: checked);
* a library user's first pose: ``from kincal.kinematics import forward_kinematics`` and one
  call on ARIA (the imports, the model file, numba's set-up and the kernel from the cache);
* ``kincal --help`` (the console script's ``kincal.cli.main``);
* ``kincal calibrate DATA.csv --robot aria --out-dir OUT`` of 10 poses, the default three
  methods, with a warm numba cache: the data are a virtual ARIA (kincal's simulation:
  manufacturing errors, compliance, encoder and fixture noise) placed in the 10 slots of the
  paper's Table 2 fixture, written as a dataset CSV;
* ``kincal compile`` into another fresh cache (the install step of ``scripts/_venv.sh``), then
  the same calibrate on that cache: a user's first run after installing;
* the same calibrate once with a fresh, empty ``NUMBA_CACHE_DIR`` (numba honours it for
  ``cache=True`` functions): the cold first run; its wall and CPU time minus the warm run's
  median is the compile cost (the kernels are compiled and written to that cache). A second
  run in the same directory checks that the cache was written (it must be warm again);
* in this process, one pose per call: ``forward_kinematics(robot, q)`` with ``q`` of shape
  (6,) and (1, 6), 2,000 calls per round, this thread's CPU time (``time.thread_time``), beside
  pinocchio's ``forwardKinematics`` per pose (its floor, without reading the result; the
  model and the loop are ``bench_kinematics.py``'s, imported from it).

Bytecode: the children run without ``PYTHONDONTWRITEBYTECODE`` (a warm run means warm ``.pyc``
files too, as after ``pip install``); one untimed run of each command before the rounds writes
them. Targets (issue 15): ``kincal --help`` < 0.3 s, ``kincal calibrate`` of 10 poses < 0.8 s
wall warm, a cold first run < 2 s of compile, one pose per call < 3 us. Wall times on a shared
machine include the time other processes hold the cores; the load average is printed.

Run ``benchmarks/run.sh`` or ``.venv/bin/python benchmarks/bench_startup.py [--repeats R]``.
Exit status 1 when a command fails; a missed target prints FAIL.
"""

from __future__ import annotations

import os

# single thread, before numpy / numba are imported (also inherited by the subprocesses)
for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from kincal.cli import START_UP_THRESHOLD  # noqa: E402
from kincal.dataset import write_csv  # noqa: E402
from kincal.fixture import aria_table2  # noqa: E402
from kincal.kinematics import forward_kinematics  # noqa: E402
from kincal.robots import aria  # noqa: E402
from kincal.simulation import virtual_robot  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_kinematics  # noqa: E402

HELP_TARGET_S = 0.3
CALIBRATE_TARGET_S = 0.8
COMPILE_TARGET_S = 2.0
ONE_POSE_TARGET_US = 3.0
SRC = Path(__file__).resolve().parents[1] / "src"

#: a console script is ``from kincal.cli import main; sys.exit(main())``: the same, without
#: depending on where (or whether) the package is installed
KINCAL = "import sys; from kincal.cli import main; sys.argv[0] = 'kincal'; sys.exit(main())"
IMPORT_KINCAL = (
    "import sys, kincal; heavy = [m for m in ('scipy', 'numba', 'numpy') if m in sys.modules]; "
    "sys.exit(f'import kincal loaded {heavy}' if heavy else 0)"
)
# the floor rows run with the garbage-collector settings of kincal.cli.main, so they compare
GC = f"import gc; gc.set_threshold({START_UP_THRESHOLD})\n"
DEPENDENCIES = GC + "import numpy, numba, scipy.optimize\ngc.freeze()\n"
FIRST_KERNEL = GC + (
    "import numpy as np, numba, scipy.optimize\n"
    "from kincal import _kernels\n"
    "n = 6\n"
    "P = np.zeros(_kernels.P_TAIL * n + _kernels.P_SIZE_TAIL)\n"
    "_kernels.fk_pose_kernel(np.zeros((1, n)), P, np.empty((1, 4, 4)))\n"
    "gc.freeze()\n"
)
FIRST_FK = (
    "import numpy as np\n"
    "from kincal.kinematics import forward_kinematics\n"
    "from kincal.robots import aria\n"
    "forward_kinematics(aria(), np.zeros(6))\n"
)


def child_env(**extra: str) -> dict[str, str]:
    """The children's environment: this tree's ``src`` first, bytecode caching on."""
    env = dict(os.environ, **extra)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(SRC), *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]]
    )
    return env


def run_child(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall and CPU time (user + system) of one child process; raises if it fails."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stderr.close()
    if proc.returncode != 0:
        raise RuntimeError(
            f"{' '.join(argv)} exited {proc.returncode}:\n{err.decode(errors='replace')}"
        )
    return wall, usage.ru_utime + usage.ru_stime


def make_dataset(path: Path) -> int:
    """10 poses of a virtual ARIA in the Table 2 fixture, as a dataset CSV; returns the rows."""
    robot = aria()
    design = aria_table2()
    ds, reached = virtual_robot(robot, rng=7).place(design.poses, design.seed, rng=8)
    if not reached.all():
        raise RuntimeError("the virtual ARIA does not reach every Table 2 slot")
    write_csv(path, ds, robot)
    return len(ds)


def summary(values: list[float]) -> tuple[float, float]:
    return statistics.median(values), min(values)


def one_pose_rows(rounds: int) -> dict[str, list[float]]:
    """Per-call CPU time [us] of kincal FK (q (6,) and (1, 6)) and pinocchio, interleaved."""
    robot = aria()
    rng = np.random.default_rng(20240501)
    q = bench_kinematics.random_joints(robot, rng, 2_000)
    flat = [np.ascontiguousarray(q[k]) for k in range(q.shape[0])]
    rows = [np.ascontiguousarray(q[k : k + 1]) for k in range(q.shape[0])]
    for qk in (flat[0], rows[0]):
        forward_kinematics(robot, qk)  # first call: loads the kernel from the cache

    def kincal_calls(qs: list[np.ndarray]) -> Callable[[], None]:
        def calls() -> None:
            for qk in qs:
                forward_kinematics(robot, qk)

        return calls

    tasks: dict[str, Callable[[], None]] = {
        "kincal forward_kinematics, q (6,)": kincal_calls(flat),
        "kincal forward_kinematics, q (1, 6)": kincal_calls(rows),
    }
    if bench_kinematics.pin is not None:
        model, _ = bench_kinematics.pinocchio_model(robot)
        data = model.createData()
        qp = np.ascontiguousarray(q)
        tasks["pinocchio forwardKinematics only"] = lambda: bench_kinematics.pin_fk_only(
            model, data, qp
        )
    out: dict[str, list[float]] = {name: [] for name in tasks}
    for _ in range(rounds):
        for name, fn in tasks.items():
            t0 = time.thread_time()
            fn()
            out[name].append((time.thread_time() - t0) / q.shape[0] * 1e6)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds (median, min)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold (fresh cache) run")
    args = ap.parse_args(argv)
    R = max(1, args.repeats)

    print("# bench_startup: start-up and per-call cost")
    print(f"date     {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}")  # noqa: UP017
    print(f"machine  {bench_kinematics.machine()}")
    print(f"versions python {platform.python_version()}, numpy {np.__version__}, "
          f"numba {numba.__version__}")  # fmt: skip
    load0 = os.getloadavg()
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="kincal-bench-startup-") as tmp:
        data = Path(tmp) / "aria_table2_10.csv"
        rows = make_dataset(data)
        print(f"data     {rows} poses of a virtual ARIA in the Table 2 fixture ({data.name})")
        py = sys.executable
        env = child_env()
        calibrate = ["calibrate", str(data), "--robot", "aria", "--out-dir", str(Path(tmp) / "o")]
        commands: dict[str, list[str]] = {
            "python -c pass": [py, "-c", "pass"],
            "import numpy, numba, scipy.optimize": [py, "-c", DEPENDENCIES],
            "  + first call of a cached numba kernel": [py, "-c", FIRST_KERNEL],
            "import kincal (no scipy, numba, numpy)": [py, "-c", IMPORT_KINCAL],
            "first forward_kinematics (import, 1 pose)": [py, "-c", FIRST_FK],
            "kincal --help": [py, "-c", KINCAL, "--help"],
            "kincal calibrate, 10 poses, warm": [py, "-c", KINCAL, *calibrate],
        }
        for argv_ in commands.values():  # untimed: writes the .pyc files and the numba cache
            run_child(argv_, env)
        times: dict[str, tuple[list[float], list[float]]] = {c: ([], []) for c in commands}
        for _ in range(R):
            for name, argv_ in commands.items():
                wall, cpu = run_child(argv_, env)
                times[name][0].append(wall)
                times[name][1].append(cpu)
        cold: list[tuple[str, float, float]] = []
        precompiled: list[tuple[str, float, float]] = []
        if not args.no_cold:
            with tempfile.TemporaryDirectory(prefix="kincal-numba-cache-") as cache:
                cold_env = child_env(NUMBA_CACHE_DIR=cache)
                for label in ("cold (fresh NUMBA_CACHE_DIR)", "again (that cache, now warm)"):
                    wall, cpu = run_child([py, "-c", KINCAL, *calibrate], cold_env)
                    cold.append((label, wall, cpu))
                n_cached = len(list(Path(cache).rglob("*.nbi")))
            # the install step (scripts/_venv.sh): `kincal compile` into an empty cache, then
            # the user's first calibrate on it
            with tempfile.TemporaryDirectory(prefix="kincal-numba-cache-") as cache:
                pre_env = child_env(NUMBA_CACHE_DIR=cache)
                for label, argv_ in (
                    ("kincal compile (fresh NUMBA_CACHE_DIR)", ["compile"]),
                    ("first calibrate after kincal compile", calibrate),
                ):
                    wall, cpu = run_child([py, "-c", KINCAL, *argv_], pre_env)
                    precompiled.append((label, wall, cpu))
    load1 = os.getloadavg()

    print(f"\nfresh interpreters, {R} interleaved rounds; wall and CPU (user + sys) in s")
    print(f"{'command':44s} {'wall med':>9s} {'wall min':>9s} {'CPU med':>9s} {'CPU min':>9s}")
    for name, (walls, cpus) in times.items():
        (wm, wn), (cm, cn) = summary(walls), summary(cpus)
        print(f"{name:44s} {wm:9.3f} {wn:9.3f} {cm:9.3f} {cn:9.3f}")
    warm_wall = statistics.median(times["kincal calibrate, 10 poses, warm"][0])
    warm_cpu = statistics.median(times["kincal calibrate, 10 poses, warm"][1])
    help_wall = statistics.median(times["kincal --help"][0])

    def compile_cost(title: str, run: tuple[str, float, float], note: str = "") -> None:
        """A calibrate's time minus the warm median: the compile it waited for."""
        print(f"{title:44s} wall {run[1] - warm_wall:7.3f}  CPU {run[2] - warm_cpu:7.3f}{note}")

    for label, wall, cpu in cold:
        print(f"kincal calibrate, 10 poses, {label:30s} wall {wall:7.3f}  CPU {cpu:7.3f}")
    if cold:
        compile_cost("compile cost (cold - warm median)", cold[0],
                     f"  ({n_cached} kernels written to the cache)")  # fmt: skip
    for label, wall, cpu in precompiled:
        print(f"{label:44s} wall {wall:7.3f}  CPU {cpu:7.3f}")
    if precompiled:
        compile_cost("compile cost after kincal compile (first - warm median)", precompiled[1])

    one = one_pose_rows(R)
    print(f"\none pose per call, this process, CPU time per call in us ({R} rounds of 2,000)")
    for name, values in one.items():
        med, low = summary(values)
        print(f"{name:44s} med {med:6.2f}  min {low:6.2f}")
    one_us = max(statistics.median(v) for k, v in one.items() if k.startswith("kincal"))
    pin_rows = [v for k, v in one.items() if k.startswith("pinocchio")]
    if pin_rows:
        print(f"kincal (slower of the two shapes) / pinocchio: "
              f"{one_us / statistics.median(pin_rows[0]):.2f}x the time")  # fmt: skip
    else:
        print(f"pinocchio unavailable ({bench_kinematics.PIN_ERROR})")
    print(f"\nload average {load0[0]:.2f} at the start, {load1[0]:.2f} after the subprocesses")

    def verdict(label: str, ok: bool) -> str:
        if not ok:
            failed.append(label)
        return f"{label}: {'PASS' if ok else 'FAIL'}"

    verdicts = [
        verdict(f"kincal --help < {HELP_TARGET_S} s wall", help_wall < HELP_TARGET_S),
        verdict(
            f"calibrate 10 poses < {CALIBRATE_TARGET_S} s wall", warm_wall < CALIBRATE_TARGET_S
        ),
        verdict(f"one pose < {ONE_POSE_TARGET_US} us", one_us < ONE_POSE_TARGET_US),
    ]
    if cold:
        ok = cold[0][1] - warm_wall < COMPILE_TARGET_S
        verdicts.append(verdict(f"cold compile < {COMPILE_TARGET_S} s wall", ok))
    if precompiled:
        ok = precompiled[1][1] - warm_wall < COMPILE_TARGET_S
        verdicts.append(verdict(f"after kincal compile < {COMPILE_TARGET_S} s of compile", ok))
    print("targets  " + "; ".join(verdicts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
