"""How far ``ray_directions="rotated"`` ranges are from the exact ones, as stamped rows.

Two measurements, each over fixed and generated worlds:

* **poses**: N = 8 robots at uniformly random positions in each world's bounds and headings
  uniform in [-pi, pi) plus up to 20 whole turns, both modes' ranges of the same poses
  (:meth:`deform_env.sensors.SensorSuite.scan`): how many of the ranges differ at all, and the
  largest absolute (m) and relative difference;
* **episodes**: N = 4 robots, the same seeds and random actions in both modes (the physics
  does not read the rays, so the poses stay the same): how many float32 observation values
  differ, and by how much at most.

Usage::

    python benchmarks/ray_directions_check.py [--seeds 500:508] [--poses 50] [--steps 200] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

SCENARIOS = ("corridor", "open", "random_forest", "random_maze", "random_funnel")


def _seeds(text: str) -> range:
    lo, _, hi = text.partition(":")
    if not hi or int(hi) <= int(lo):
        raise argparse.ArgumentTypeError(f"--seeds must be LO:HI with HI > LO, got {text!r}")
    return range(int(lo), int(hi))


def poses(scenario: str, seeds: range, count: int) -> dict:
    """Both modes' ranges of ``count`` random poses of 8 robots per seed's world."""
    import deform_env
    from deform_env.sensors import DepthCamera, Lidar, SensorSuite

    exact, rotated = SensorSuite(Lidar(), DepthCamera()), SensorSuite(Lidar(), DepthCamera(), "rotated")
    env = deform_env.parallel_env(scenario=scenario, num_robots=8)
    rays = differ = 0
    worst = worst_rel = 0.0
    for seed in seeds:
        env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        (x0, y0), (x1, y1) = env.obstacles.bounds
        for _ in range(count):
            p = np.column_stack([rng.uniform(x0, x1, 8), rng.uniform(y0, y1, 8)])
            h = rng.uniform(-np.pi, np.pi, 8) + 2 * np.pi * rng.integers(-20, 21, 8)
            a = np.concatenate(exact.scan(env.obstacles, p, h, env.robot.radius), 1)
            b = np.concatenate(rotated.scan(env.obstacles, p, h, env.robot.radius), 1)
            gap = np.abs(a - b)
            rays += gap.size
            differ += int((gap > 0).sum())
            worst = max(worst, float(gap.max()))
            worst_rel = max(worst_rel, float((gap / a).max()))
    return {"rays": rays, "differ": differ, "max_abs_m": worst, "max_rel": worst_rel}


def episodes(scenario: str, seeds: range, steps: int) -> dict:
    """Both modes' float32 observations over the same seeds and random actions."""
    import deform_env

    envs = [deform_env.parallel_env(scenario=scenario, num_robots=4, max_cycles=steps, ray_directions=m) for m in ("exact", "rotated")]
    values = differ = step_count = steps_differ = 0
    worst = 0.0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        outs = [e.reset(seed=seed)[0] for e in envs]
        while True:
            a = np.stack([outs[0][k] for k in envs[0].possible_agents])
            b = np.stack([outs[1][k] for k in envs[1].possible_agents])
            gap = np.abs(a.astype(np.float64) - b)
            values += gap.size
            step_count += 1
            differ += int((gap > 0).sum())
            steps_differ += bool((gap > 0).any())
            worst = max(worst, float(gap.max()))
            if not envs[0].agents:
                break
            act = {k: rng.uniform(-1, 1, 2).astype(np.float32) for k in envs[0].agents}
            outs = [e.step(act)[0] for e in envs]
            if not np.array_equal(envs[0].pose[0], envs[1].pose[0]):
                raise AssertionError(f"{scenario} seed {seed}: the poses parted, which the rays cannot cause")
    return {"observations": step_count, "observations_differ": steps_differ, "values": values, "values_differ": differ, "max_abs": worst}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=_seeds, default=_seeds("500:508"))
    ap.add_argument("--poses", type=int, default=50, help="random poses per seed and scenario")
    ap.add_argument("--steps", type=int, default=200, help="episode length (max_cycles) of the episodes")
    ap.add_argument("--out", default=None, help="write the stamped rows to this JSON file")
    args = ap.parse_args()
    from deform_env.provenance import provenance

    rows = []
    for scen in SCENARIOS:
        row = {"scenario": scen, "seeds": f"{args.seeds.start}:{args.seeds.stop}", "poses": poses(scen, args.seeds, args.poses),
               "episodes": episodes(scen, args.seeds, args.steps)}
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    out = {"provenance": provenance(), "argv": sys.argv[1:], "rows": rows}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
