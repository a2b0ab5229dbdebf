"""Busy processes beside a measurement: the ``--load K`` of the benchmarks, so the same figures
can be read quiet and under load."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["busy"]


def _spin(stop) -> None:
    """A busy loop (one core) until ``stop`` is set."""
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


@contextmanager
def busy(k: int) -> Iterator[None]:
    """``k`` processes each spinning a pure-Python loop (one core each) for the block (0: none)."""
    if k < 0:
        raise ValueError(f"the load must be >= 0 busy processes, got {k}")
    stop = mp.Event()
    spinners = [mp.Process(target=_spin, args=(stop,), daemon=True) for _ in range(k)]
    for p in spinners:
        p.start()
    try:
        yield
    finally:
        stop.set()
        for p in spinners:
            p.join(5)
