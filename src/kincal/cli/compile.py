"""``kincal compile``: compile the numba kernels into numba's cache before the first real run."""

from __future__ import annotations

import time

from kincal.cli._common import console, err_console, escape, fail

#: exit code when numba could not write its cache
EXIT_NOT_STORED = 1

__all__ = ["compile_kernels"]


def compile_kernels() -> None:
    """Compile kincal's kernels for this machine, so that the first calibration starts at once.

    numba compiles each kernel on its first call and caches the machine code (next to the
    installed package, or under NUMBA_CACHE_DIR). This runs small calibrations of a virtual
    ARIA (pose and marker data, the three methods) and a two-robot Monte Carlo evaluation of
    the Table 2 fixture, which reach every kernel. Run it once after installing or upgrading
    kincal or numba; scripts/_venv.sh does. With KINCAL_THREADS above 1 it also compiles the
    parallel kernels. Exit 1 when numba could not write its cache.
    """
    from rich.table import Table

    from kincal.precompile import compile_kernels as compile_all

    t0 = time.perf_counter()
    rows = compile_all(
        lambda step: err_console.print(f"compiling: {escape(step)}", highlight=False)
    )
    wall = time.perf_counter() - t0
    table = Table(title="numba kernels", show_lines=False)
    for col in ("kernel", "compiled", "from the cache", "compile [s]"):
        table.add_column(escape(col), justify="left" if col == "kernel" else "right")
    for r in rows:
        table.add_row(r.name, str(r.compiled), str(r.loaded), f"{r.seconds:.2f}")
    console.print(table)
    compiled = sum(r.compiled for r in rows)
    console.print(
        f"{compiled} signature(s) compiled, {sum(r.loaded for r in rows)} loaded from the cache, "
        f"{wall:.1f} s; cache: {escape(', '.join(sorted({r.cache for r in rows})))}",
        highlight=False,
    )
    lost = [r for r in rows if not r.stored]
    if lost:
        fail(
            f"numba did not write its cache for {', '.join(r.name for r in lost)} (in "
            f"{', '.join(sorted({r.cache for r in lost}))}): the next run compiles again; set "
            "NUMBA_CACHE_DIR to a writable folder",
            EXIT_NOT_STORED,
        )
