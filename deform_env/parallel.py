"""Worker processes for many episodes at once (evaluation sweeps, expert demonstrations).

:func:`parallel_map` maps a picklable function over jobs in ``workers`` processes (in this
process when ``workers == 1``) and returns the results in job order, so a result never depends
on the number of workers; with ``progress`` it shows a bar.

Worker processes run their numerical libraries single-threaded (``OMP_NUM_THREADS``,
``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS`` default to 1 for them): an episode is
single-threaded, so ``W`` workers use ``W`` cores.  Measured here, two expert episodes side by
side on 2 cores each ran 2.2x slower than alone while OpenBLAS spun threads of its own, and as
fast as alone with one thread each.  Set the variables yourself to override.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

__all__ = ["process_pool", "parallel_map", "iter_parallel", "default_workers", "single_threaded_libraries", "WorkerLost", "interruptible"]

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_libraries() -> None:
    """Default the thread counts of OpenMP, OpenBLAS and MKL to 1 for processes started from now
    on (variables already set are kept)."""
    for var in _THREAD_VARIABLES:
        os.environ.setdefault(var, "1")


_interrupted = False


def _on_sigint(signum: int, frame: Any) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def interruptible():
    """Within this block Ctrl-C (SIGINT) raises KeyboardInterrupt, even when the process was
    started from a shell that ignores SIGINT in background jobs, and it is also remembered: a
    KeyboardInterrupt that lands inside a finaliser (pymunk frees its spaces in a garbage
    collector callback, where Python prints the exception and drops it) still stops
    :func:`iter_parallel` at the next finished job.  The previous handler is restored on exit."""
    import signal

    global _interrupted
    _interrupted = False
    previous = signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _interrupted = False


def _check_interrupt() -> None:
    if _interrupted:
        raise KeyboardInterrupt


def default_workers(jobs: int, workers: int | None = None) -> int:
    """``workers`` (default: every core), at least 1 and at most ``jobs``."""
    return max(1, min(workers or os.cpu_count() or 1, jobs or 1))


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A worker pool whose processes start clean (``forkserver``, else ``spawn``), never by a
    bare ``fork``: forking a process that already runs threads (torch's, tqdm's, a pool's)
    can deadlock the child."""
    import multiprocessing as mp

    single_threaded_libraries()
    method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(method))


class WorkerLost(RuntimeError):
    """A worker process died (killed, out of memory) before it returned the job's result."""


def _indexed(fn: Callable[[Any], Any], item: tuple[int, Any]) -> tuple[int, Any]:
    return item[0], fn(item[1])


def iter_parallel(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int | None = None, progress: bool = False, desc: str = "episodes"):
    """Yield ``(job, result)`` as each job finishes, in ``workers`` processes (in this process
    when ``workers == 1``), with a progress bar if ``progress``.  A job whose worker died yields
    a :class:`WorkerLost` as its result.  Ctrl-C (KeyboardInterrupt) cancels the jobs not
    started and stops the workers at once."""
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    jobs = list(jobs)
    workers = default_workers(len(jobs), workers)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc=desc, mininterval=0.5)
    pool = process_pool(workers) if workers > 1 else None
    try:
        if pool is None:
            for j in jobs:
                r = fn(j)
                _check_interrupt()
                if bar:
                    bar.update()
                yield j, r
            return
        futures = {pool.submit(fn, j): j for j in jobs}
        for f in as_completed(futures):
            try:
                r = f.result()
            except BrokenProcessPool as e:
                r = WorkerLost(f"worker lost: {e}")
            _check_interrupt()
            if bar:
                bar.update()
            yield futures[f], r
    except BaseException:
        if pool is not None:
            procs = list((getattr(pool, "_processes", None) or {}).values())  # before shutdown, which clears the table
            pool.shutdown(wait=False, cancel_futures=True)
            for proc in procs:  # stop running episodes now, not after them
                proc.terminate()
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if bar:
            bar.close()


def parallel_map(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int | None = None, progress: bool = False, desc: str = "episodes") -> list[Any]:
    """``[fn(j) for j in jobs]`` in worker processes, in job order (see the module docstring).

    Raises:
        WorkerLost: a worker process died.
    """
    from functools import partial

    out: dict[int, Any] = {}
    for _, r in iter_parallel(partial(_indexed, fn), list(enumerate(jobs)), workers, progress, desc):
        if isinstance(r, WorkerLost):
            raise r
        out[r[0]] = r[1]
    return [out[k] for k in sorted(out)]
