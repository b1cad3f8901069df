"""Ground floor: the one parallel map, for every Monte Carlo user.

``parallel_map(fn, tasks)`` returns ``[fn(*args) for args in tasks]`` in task order, whatever
order the processes finish in, so a seeded computation gives the same numbers on one core, on
``jobs`` processes (this one and ``jobs - 1`` loky workers, one BLAS thread each) or on a Dask
cluster. Randomness enters through the task arguments (``np.random.SeedSequence`` children),
never through the workers.

With ``jobs > 1`` this process computes too: it takes the first chunk of tasks itself (the
callers put the longest first) while the workers start, and the chunks are handed out one at a
time to whichever process is free (a thread of this process feeds the workers), so a task
never waits behind another in a busy worker's queue while a core idles. A study that will map
later can start the workers early (:func:`start_workers`): their start-up (the imports of
numpy, scipy, numba and kincal, about a second of CPU each) then overlaps this process's work.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

from kincal.errors import InputError

__all__ = ["CHUNKS_PER_WORKER", "WORKER_ENV", "parallel_map", "start_workers"]

#: default chunks per process: enough that the processes finish together (with four, a
#: 1,000-robot run on 2 processes has chunks of 125 robots, seconds each, and a core idles
#: while the last one runs), few enough that sending the shared context with each chunk costs
#: nothing
CHUNKS_PER_WORKER = 16

#: environment of worker processes: the problems are small (tens of rows by tens of columns),
#: and multithreaded BLAS on them is several times slower on a loaded machine.
WORKER_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}

#: idle workers exit after this many seconds (the next map starts them again)
WORKER_TIMEOUT_S = 30


def _run_chunk(fn: Callable[..., Any], chunk: Sequence[tuple[Any, ...]]) -> list[Any]:
    return [fn(*args) for args in chunk]


def _executor(workers: int) -> Any:
    from joblib.externals.loky import get_reusable_executor

    return get_reusable_executor(max_workers=workers, env=WORKER_ENV, timeout=WORKER_TIMEOUT_S)


def _processes(jobs: int) -> int:
    if jobs == -1:
        import joblib

        return int(joblib.cpu_count())
    return max(int(jobs), 1)


def start_workers(jobs: int, warm: Callable[[], Any] | None = None) -> None:
    """Start the ``jobs - 1`` worker processes of a later ``parallel_map(..., jobs=jobs)`` now;
    returns at once (nothing to do for ``jobs == 1``). Each worker calls ``warm()``, a
    module-level function: unpickling it imports its module (and what that imports), and it
    may import more (matplotlib for the figures)."""
    helpers = _processes(jobs) - 1
    if helpers < 1:
        return
    ex = _executor(helpers)
    for _ in range(helpers):
        ex.submit(_run_chunk, _nothing if warm is None else warm, [()])


def _nothing() -> None:
    """A worker's first task when there is nothing to warm."""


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
        1: in this process; ``k > 1``: ``k`` processes, this one and ``k - 1`` workers; -1:
        one per core.
    dask_scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``): run on that cluster instead.
    chunk : int, optional
        Tasks per call (default: about :data:`CHUNKS_PER_WORKER` chunks per process).
    on_done : callable, optional
        Called in this thread with the number of tasks finished so far, once per finished
        chunk (in this process's chunks' gaps: a worker's chunk is counted when this process
        is between two of its own).
    """
    n = len(tasks)
    if (jobs == 1 and dask_scheduler is None) or n == 0:
        out = []
        for args in tasks:
            out.append(fn(*args))
            if on_done is not None:
                on_done(len(out))
        return out
    workers = _processes(jobs)
    size = chunk if chunk is not None else max(1, math.ceil(n / (CHUNKS_PER_WORKER * workers)))
    chunks = [tasks[a : a + size] for a in range(0, n, size)]
    if dask_scheduler is not None:
        return _on_dask(fn, chunks, dask_scheduler, on_done)
    if workers == 1 or len(chunks) == 1:
        return parallel_map(fn, tasks, on_done=on_done)
    return _shared(fn, chunks, min(workers - 1, len(chunks) - 1), on_done)


def _shared(
    fn: Callable[..., Any],
    chunks: Sequence[Sequence[tuple[Any, ...]]],
    helpers: int,
    on_done: Callable[[int], None] | None,
) -> list[Any]:
    """The chunks shared by this process and ``helpers`` workers, one at a time to whichever
    is free; results in chunk order."""
    from concurrent.futures import FIRST_COMPLETED, wait

    results: list[list[Any] | None] = [None] * len(chunks)
    finished: list[int] = []  # sizes of the chunks finished, in the order they finished
    lock = threading.Lock()
    state = {"next": 0, "stop": False}
    errors: list[BaseException] = []

    def take() -> int | None:
        with lock:
            i = state["next"]
            if state["stop"] or i >= len(chunks):
                return None
            state["next"] = i + 1
            return i

    def feed(ex: Any) -> None:
        """Keep one chunk in each worker; hand out the next one as one finishes."""
        running: dict[Any, int] = {}
        try:
            for _ in range(helpers):
                i = take()
                if i is None:
                    break
                running[ex.submit(_run_chunk, fn, chunks[i])] = i
            while running:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    i = running.pop(f)
                    results[i] = f.result()
                    with lock:
                        finished.append(len(chunks[i]))
                    j = take()
                    if j is not None:
                        running[ex.submit(_run_chunk, fn, chunks[j])] = j
        except BaseException as exc:  # a worker's task failed: stop handing out chunks
            with lock:
                state["stop"] = True
            errors.append(exc)
            for f in running:
                f.cancel()

    count = [0]

    def report() -> None:
        if on_done is None:
            return
        with lock:
            sizes, finished[:] = finished[:], []
        for s in sizes:
            count[0] += s
            on_done(count[0])

    i = take()  # this process takes the first (longest) chunk before any worker
    feeder = threading.Thread(target=feed, args=(_executor(helpers),), daemon=True)
    feeder.start()
    try:
        while i is not None:
            results[i] = _run_chunk(fn, chunks[i])
            with lock:
                finished.append(len(chunks[i]))
            report()
            i = take()
    finally:
        with lock:
            state["stop"] = state["stop"] or i is not None  # this process's chunk raised
        feeder.join()
    if errors:
        raise errors[0]
    report()
    return [r for part in results for r in (part or [])]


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
