"""The timing loop every section of ``benchmarks/env_throughput.py`` shares: the measured
things interleaved in rounds and chunks, so that machine noise hits them alike, and the median
and 95th percentile over the chunks."""

from __future__ import annotations

import statistics
from collections.abc import Callable

import numpy as np

__all__ = ["interleave", "numba_thread_count", "stats"]


def stats(chunks: list[tuple[int, float]]) -> dict:
    """``{"median": steps/s, "p95_us": step time at the 95th percentile, "chunks": k}`` of (steps, seconds) chunks."""
    per_step = sorted(t / n for n, t in chunks)
    rates = [n / t for n, t in chunks]
    p95 = per_step[min(len(per_step) - 1, int(np.ceil(0.95 * len(per_step))) - 1)]
    return {"median": statistics.median(rates), "p95_us": p95 * 1e6, "chunks": len(chunks)}


def interleave(runners: dict[str, Callable[[int], float]], budget: dict[str, int], rounds: int, chunk: dict[str, int],
               pairs: dict[str, str] | None = None, compare: list[tuple[str, str]] | None = None) -> dict[str, dict]:
    """Each runner for ``budget[name]`` steps per round in chunks, the rounds interleaved and,
    within a round, the runners taking turns chunk by chunk (their k-th chunks in one pass), so
    that a drift of the machine's speed within a round hits every runner alike.

    ``pairs``: ``{other: ours}``; ``other`` then runs no chunks of its own, but one of the same
    size beside each of ``ours`` (after it, then before the next, in turn), and its stats get
    ``paired_ratio``, the median over those pairs of its chunk's time over ours (chunk pairs a
    few ms apart see the same machine).

    ``compare``: ``(variant, reference)`` pairs; the variant's stats get ``time_ratio_vs``
    ``{reference: r}``, the median over the passes of its time per step over the reference's in
    the same pass (below 1: the variant is faster)."""
    pairs = pairs or {}
    partner = {ours: other for other, ours in pairs.items()}
    chunks: dict[str, list] = {k: [] for k in runners}
    passes: dict[str, list] = {k: [] for k in runners}  # the pass of each chunk
    mine = [name for name in runners if name not in pairs]
    p = 0
    for _ in range(rounds):
        left = {name: budget[name] for name in mine}
        k = 0
        while any(v > 0 for v in left.values()):
            for name in mine:
                if left[name] <= 0:
                    continue
                run, c = runners[name], min(chunk[name], left[name])
                if name in partner and k % 2:  # the pair's order alternates, so neither is always first
                    chunks[partner[name]].append((c, runners[partner[name]](c)))
                    chunks[name].append((c, run(c)))
                else:
                    chunks[name].append((c, run(c)))
                    if name in partner:
                        chunks[partner[name]].append((c, runners[partner[name]](c)))
                passes[name].append(p)
                left[name] -= c
            k += 1
            p += 1
    out = {k: stats(v) for k, v in chunks.items()}
    for other, ours in pairs.items():
        out[other]["paired_ratio"] = statistics.median(t / u for (_, t), (_, u) in zip(chunks[other], chunks[ours]))
    for variant, ref in compare or ():
        at = {q: t / n for q, (n, t) in zip(passes[ref], chunks[ref])}
        r = [(t / n) / at[q] for q, (n, t) in zip(passes[variant], chunks[variant]) if q in at]
        if r:
            out[variant].setdefault("time_ratio_vs", {})[ref] = statistics.median(r)
    return out


def numba_thread_count() -> int:
    """numba's threads in this process (``NUMBA_NUM_THREADS``): the most a variant may ask for."""
    import numba

    return numba.config.NUMBA_NUM_THREADS
