"""The single-env timing loop of ``benchmarks/env_throughput.py``, also run by the
``--single-baseline-commit`` children (it imports nothing of the project, so a child that runs
it still imports its own checkout's packages only)."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["pz_runner"]


def pz_runner(env, seed: int = 0) -> Callable[[int], float]:
    """A function timing ``k`` steps (seconds) of a PettingZoo parallel env with a pool of 256
    seeded random joint actions, resetting a finished episode."""
    env.reset(seed=seed)
    for a in env.possible_agents:
        env.action_space(a).seed(seed)
    pool = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(256)]
    state = {"k": 0}

    def run(steps: int) -> float:
        t0 = time.perf_counter()
        k = state["k"]
        for _ in range(steps):
            if not env.agents:
                env.reset()
            acts = pool[k % 256]
            env.step({a: acts[a] for a in env.agents})
            k += 1
        state["k"] = k
        return time.perf_counter() - t0

    return run
