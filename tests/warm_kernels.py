"""Compile the numba kernels into their on-disk cache once (``make install`` runs this).

numba compiles a ``cache=True`` kernel the first time a process calls it and keeps the machine
code in ``__pycache__`` beside the source; every later process loads it.  In a fresh clone the
first env step therefore takes most of a minute, and two pytest workers would each pay it at
once.  This script calls every cached kernel the package has (a 3-step episode with both sensors and
the metrics at N = 4 and N = 50 through ``deform_env.rollout``, the many-worlds env with and without its metrics and on two threads, the expert's goal minimisers), so a fresh
install pays it here, once.  It prints how long that took; a second run takes seconds.

Usage: ``python tests/warm_kernels.py``
"""

from __future__ import annotations

import time

import numpy as np


def main() -> None:
    t0 = time.perf_counter()
    from deform_lab.numba_cache import refresh

    refresh()  # a cache built from other sources would be loaded, not rebuilt (see the module)
    import deform_env
    from deform_env.registry import make_policy
    from deform_env.vector import VectorFormationEnv

    # short episodes through the one episode loop: random actions at N = 4 and 50, then the expert
    for scenario, n, policy in (("corridor", 4, "random"), ("open", 50, "random"), ("obstacle_rich", 4, "deform")):
        deform_env.rollout(deform_env.parallel_env(scenario=scenario, num_robots=n, max_cycles=3), make_policy(policy), 0)
    import numba

    two = min(2, numba.config.NUMBA_NUM_THREADS)
    for metrics, threads in ((True, 1), (False, 1), (False, two)):  # two threads (where numba has them): the parallel kernels
        vec = VectorFormationEnv(2, scenario="corridor", metrics=metrics, max_cycles=3, threads=threads)
        vec.reset(seed=0)
        for _ in range(3):
            vec.step(np.full((2, vec.num_robots, 2), 0.5, np.float32))
    print(f"numba kernels compiled or loaded from their cache in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
