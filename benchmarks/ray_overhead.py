"""The Ray backend's cost per episode against the local process pool, on the same episodes.

Runs the same ``--episodes`` episodes (policy ``--policy`` on ``--scenario``, seeds 0..E-1,
``--max-cycles`` steps each) with ``evaluate(backend="local")`` on 1 and on 2 workers and with
``evaluate(backend="ray")`` on a local Ray of 2 CPUs, ``--rounds`` times each (Ray is started
once, before the first timed round, so its start-up is reported apart), and prints the wall
time per episode (median and p95 over the rounds), the speed-up from 1 to 2 local workers,
and Ray's overhead per task: (Ray wall - local 2-worker wall) / episodes.  It also checks that
the two backends gave the same rows (the timing fields aside).

Usage::

    python benchmarks/ray_overhead.py [--episodes 20] [--rounds 3] [--policy deform]
        [--scenario open] [--max-cycles 60] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np  # noqa: E402

TIMING = ("policy_ms_mean", "policy_ms_p95")


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def measure(episodes: int, rounds: int, policy: str, scenario: str, max_cycles: int) -> dict:
    from deform_lab.evaluation import evaluate
    from deform_lab.ray_backend import init

    args = ([policy], [scenario], range(episodes))
    kw = {"max_cycles": max_cycles, "progress": False}
    evaluate(*args[:2], [0], workers=1, **kw)  # warm the solvers' build caches of this process
    t0 = time.perf_counter()
    init(num_cpus=2)
    ray_start = time.perf_counter() - t0
    walls: dict[str, list[float]] = {"local, 1 worker": [], "local, 2 workers": [], "ray, 2 CPUs": []}
    same = True
    for _ in range(rounds):
        for name, extra in (("local, 1 worker", {"workers": 1}), ("local, 2 workers", {"workers": 2}), ("ray, 2 CPUs", {"workers": 2, "backend": "ray"})):
            t = time.perf_counter()
            rows = evaluate(*args, **kw, **extra)
            walls[name].append((time.perf_counter() - t) / episodes)
            if name == "local, 2 workers":
                ref = _strip(rows)
            elif name == "ray, 2 CPUs":
                same &= _strip(rows) == ref
    med = {k: float(np.median(v)) for k, v in walls.items()}
    return {
        "episodes": episodes,
        "rounds": rounds,
        "policy": policy,
        "scenario": scenario,
        "max_cycles": max_cycles,
        "ray_start_s": ray_start,
        "per_episode_s": {k: {"median": med[k], "p95": float(np.percentile(v, 95))} for k, v in walls.items()},
        "speedup_1_to_2_workers": med["local, 1 worker"] / med["local, 2 workers"],
        "ray_over_local": med["ray, 2 CPUs"] / med["local, 2 workers"],
        "ray_overhead_per_task_s": med["ray, 2 CPUs"] - med["local, 2 workers"],
        "same_rows": bool(same),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--policy", default="deform")
    ap.add_argument("--scenario", default="open")
    ap.add_argument("--max-cycles", type=int, default=60)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    r = measure(a.episodes, a.rounds, a.policy, a.scenario, a.max_cycles)
    if a.json:
        print(json.dumps(r))
        return
    print(f"{r['episodes']} episodes of {r['policy']} on {r['scenario']} ({r['max_cycles']} steps each), {r['rounds']} rounds; Ray start-up {r['ray_start_s']:.1f} s (once)")
    print(f"{'backend':<18} {'s / episode: median':>20} {'p95':>8}")
    for k, v in r["per_episode_s"].items():
        print(f"{k:<18} {v['median']:>20.3f} {v['p95']:>8.3f}")
    print(f"speed-up from 1 to 2 local workers: {r['speedup_1_to_2_workers']:.2f}x")
    print(f"Ray / local pool (2 each): {r['ray_over_local']:.2f}x; overhead per task {1000 * r['ray_overhead_per_task_s']:.0f} ms")
    print(f"same rows on both backends (timing fields aside): {r['same_rows']}")


if __name__ == "__main__":
    main()
