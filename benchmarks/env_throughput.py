"""Environment steps per second with random actions, beside PettingZoo MPE2's ``simple_spread``.

MPE2 renamed the env in 1.2 (``simple_spread_v4``; ``simple_spread_v3`` before): the newest
version the installed MPE2 has is used, and its name is printed.

Both envs run in this one process, interleaved in rounds so machine noise hits both alike.
Actions are drawn from each env's action spaces before timing (a pool of 256 joint actions,
reused cyclically), so the figure is the env's own cost; episodes reset as they end, so reset
cost is included at each env's natural episode length (MPE2: 25 steps; ours: the scenario's).

Usage::

    python benchmarks/env_throughput.py [--steps 3000] [--rounds 3] [--json]

Prints steps/s (median over rounds) for MPE2 (N = 3, its default) and for our env at N = 4, 12
and 50 robots with both sensors on (72 lidar + 64 depth rays per robot), and the ratio of ours
at N = 4 to MPE2 (goal: >= 1.0).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def _steps_per_second(env, steps: int, seed: int = 0) -> float:
    env.reset(seed=seed)
    for a in env.possible_agents:
        env.action_space(a).seed(seed)
    pool = [{a: env.action_space(a).sample() for a in env.possible_agents} for _ in range(256)]
    t0 = time.perf_counter()
    for k in range(steps):
        if not env.agents:
            env.reset()
        acts = pool[k % 256]
        env.step({a: acts[a] for a in env.agents})
    return steps / (time.perf_counter() - t0)


def mpe2_simple_spread():
    """``(name, module)`` of the newest ``simple_spread`` the installed MPE2 has."""
    import importlib

    for v in (4, 3):
        try:
            return f"simple_spread_v{v}", importlib.import_module(f"mpe2.simple_spread_v{v}")
        except ImportError:
            continue
    raise ImportError("mpe2 has neither simple_spread_v4 nor simple_spread_v3; install the dev extra (pip install -e '.[dev]')")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    import deform_env

    name, spread = mpe2_simple_spread()
    peer = f"mpe2_{name}_N3"
    cases = {
        peer: lambda: spread.parallel_env(),
        "deform_corridor_N4": lambda: deform_env.parallel_env(scenario="corridor", num_robots=4),
        "deform_corridor_N12": lambda: deform_env.parallel_env(scenario="corridor", num_robots=12),
        "deform_open_N50": lambda: deform_env.parallel_env(scenario="open", num_robots=50),
    }
    budget = {"deform_open_N50": max(200, args.steps // 10), "deform_corridor_N12": max(500, args.steps // 2)}
    envs = {k: f() for k, f in cases.items()}
    for e in envs.values():  # warm-up: numba compilation, caches
        _steps_per_second(e, 50)
    results: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(args.rounds):
        for k, e in envs.items():
            results[k].append(_steps_per_second(e, budget.get(k, args.steps)))
    med = {k: statistics.median(v) for k, v in results.items()}
    ratio = med["deform_corridor_N4"] / med[peer]
    if args.json:
        print(json.dumps({"steps_per_second": med, "ratio_N4_vs_mpe2": ratio, "peer": peer}))
        return
    print(f"{'env':<28}{'steps/s (median)':>18}{'robot-steps/s':>16}")
    for k, v in med.items():
        n = int(k.rsplit("N", 1)[1])
        print(f"{k:<28}{v:>18,.0f}{v * n:>16,.0f}")
    print(f"\nratio deform N=4 / MPE2 {name}: {ratio:.2f}  (goal >= 1.0)")


if __name__ == "__main__":
    main()
