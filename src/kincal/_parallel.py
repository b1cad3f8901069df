"""Ground floor: the one parallel map, for every Monte Carlo user.

``parallel_map(fn, tasks)`` returns ``[fn(*args) for args in tasks]`` in task order, whatever
order the workers finish in, so a seeded computation gives the same numbers on one core, on
``jobs`` worker processes (loky, one BLAS thread each) or on a Dask cluster. Randomness enters
through the task arguments (``np.random.SeedSequence`` children), never through the workers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from kincal.errors import InputError

__all__ = ["CHUNKS_PER_WORKER", "WORKER_ENV", "parallel_map"]

#: default chunks per worker: enough that the workers finish together (with four, a 1,000-robot
#: run on 2 workers has chunks of 125 robots, seconds each, and a core idles while the last
#: one runs), few enough that sending the shared context with each chunk costs nothing
CHUNKS_PER_WORKER = 16

#: environment of worker processes: the problems are small (tens of rows by tens of columns),
#: and multithreaded BLAS on them is several times slower on a loaded machine.
WORKER_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


def _run_chunk(fn: Callable[..., Any], chunk: Sequence[tuple[Any, ...]]) -> list[Any]:
    return [fn(*args) for args in chunk]


def parallel_map(
    fn: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 1,
    dask_scheduler: str | None = None,
    chunk: int | None = None,
    on_done: Callable[[int], None] | None = None,
) -> list[Any]:
    """``[fn(*args) for args in tasks]``, in this process or in parallel, in task order.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to the workers).
    tasks : sequence of tuples
        The arguments of each call.
    jobs : int
        1: in this process; ``k > 1``: ``k`` worker processes; -1: one per core.
    dask_scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``): run on that cluster instead.
    chunk : int, optional
        Tasks per worker call (default: about :data:`CHUNKS_PER_WORKER` chunks per worker).
    on_done : callable, optional
        Called with the number of tasks finished so far, after each finished chunk.
    """
    n = len(tasks)
    if (jobs == 1 and dask_scheduler is None) or n == 0:
        out = []
        for args in tasks:
            out.append(fn(*args))
            if on_done is not None:
                on_done(len(out))
        return out
    import joblib

    workers = joblib.cpu_count() if jobs == -1 else max(int(jobs), 1)
    size = chunk if chunk is not None else max(1, math.ceil(n / (CHUNKS_PER_WORKER * workers)))
    chunks = [tasks[a : a + size] for a in range(0, n, size)]
    if dask_scheduler is not None:
        return _on_dask(fn, chunks, dask_scheduler, on_done)
    from concurrent.futures import as_completed

    from joblib.externals.loky import get_reusable_executor

    ex = get_reusable_executor(max_workers=workers, env=WORKER_ENV, timeout=30)
    futures = [ex.submit(_run_chunk, fn, c) for c in chunks]
    done = 0
    sizes = {id(f): len(c) for f, c in zip(futures, chunks, strict=True)}
    for f in as_completed(futures):
        done += sizes[id(f)]
        if on_done is not None:
            on_done(done)
    return [r for f in futures for r in f.result()]


def _on_dask(
    fn: Callable[..., Any],
    chunks: Sequence[Sequence[tuple[Any, ...]]],
    address: str,
    on_done: Callable[[int], None] | None,
) -> list[Any]:
    import joblib
    from distributed import Client

    try:
        client = Client(address, timeout=10)  # type: ignore[no-untyped-call]
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot reach the Dask scheduler: {exc}", key=address) from None
    out: list[Any] = []
    with client, joblib.parallel_config(backend="dask"):
        calls = (joblib.delayed(_run_chunk)(fn, c) for c in chunks)
        for part in joblib.Parallel(n_jobs=-1, return_as="generator")(calls):
            out.extend(part)
            if on_done is not None:
                on_done(len(out))
    return out
