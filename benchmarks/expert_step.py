"""DEFORM expert compute time per control step, and MPC solve time per robot.

Runs the expert on ``obstacle_rich`` for N = 4, 12 and 15 robots (``--robots``; ``--steps`` control steps
each, after a short warm-up) and prints the team's compute time per step (median, p95) with the
per-stage medians, with the MPCs solved in one process and in two (``MPCConfig.workers``),
beside the budget (median / p95): N = 4 8 / 15 ms, N = 15 50 / 100 ms (real time at the
paper's 0.1 s period).  Then it replays the MPC of one robot from a recorded
N = 4 episode with each available CasADi plugin and prints the solve time per robot.

``--load K`` runs K busy processes beside the measurement (pure-Python loops, one core each),
so the same figures can be read quiet and under load; ``--out FILE`` writes them as one JSON
document stamped with the code version and the machine (:func:`deform_env.provenance.provenance`).

``--solvers fatrop,ipopt`` times the team with each MPC solver in the same run (default: the
default expert's, fatrop since expert 0.5.0), so that the two compare as a ratio.

Usage::

    python benchmarks/expert_step.py [--steps 300] [--robots 4,12,15] [--solvers fatrop,ipopt] [--json] [--load 0] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the benchmarks' own modules, however this file is loaded
from busy import busy  # noqa: E402


def team_sizes(text: str) -> list[int]:
    """``--robots``: comma-separated team sizes of at least 2, or ``[]`` if that is not what ``text`` holds."""
    try:
        sizes = [int(n) for n in text.split(",")]
    except ValueError:
        return []
    return sizes if sizes and min(sizes) >= 2 else []


def team_step_times(n: int, steps: int, scenario: str = "obstacle_rich", workers: int = 1, solver: str | None = None) -> dict:
    """The default expert's compute per team step, its MPCs solved in ``workers`` processes
    by ``solver`` (``MPCConfig.solver``; None: the default's)."""
    from dataclasses import replace

    import deform_env
    from deform_env.rollout import RecordActions, rollout
    from deform_policies.deform import DeformConfig, DeformPolicy

    c = DeformConfig()
    solver = solver or c.mpc.solver
    pol = DeformPolicy(replace(c, mpc=replace(c.mpc, workers=workers, solver=solver)))
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=n), pol, 0, hooks=[RecordActions(limit=steps + 20)])
    pol.controller.close()
    t = 1000.0 * ep.policy_s[20:]  # the first 20 steps warm the solvers up
    return {
        "num_robots": n,
        "workers": workers,
        "solver": solver,
        "steps": len(t),
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "stages_ms": pol.stage_times(),
        "mpc_failures": pol.diagnostics["mpc_failures"],
    }


def mpc_plugin_times(steps: int) -> dict:
    """Solve time per robot: replay robot 0's MPC problems of a recorded N = 4 corridor episode."""
    import deform_env
    from deform_env.rollout import RecordActions, rollout
    from deform_policies.deform import DeformConfig, DeformPolicy, MPCController
    from deform_policies.deform.config import MPCConfig
    from deform_policies.deform.mpc import UnicycleMPC

    recorded = []

    class Spy(MPCController):
        """The expert's MPC stage, keeping robot 0's problems (a controller passed in, not a patch)."""

        def command(self, i, view, state, target, v_r, w_r, obstacle_pts):
            if i == 0:
                for mpc in self.mpcs[0].values():
                    if not hasattr(mpc, "_spied"):
                        orig = mpc.solve

                        def spy(x0, x_ref, u_ref, nbrs, planes=None, orig=orig):
                            recorded.append((x0.copy(), x_ref.copy(), u_ref.copy(), np.array(nbrs, float).copy(), None if planes is None else np.array(planes, float)))
                            return orig(x0, x_ref, u_ref, nbrs, planes)

                        mpc.solve, mpc._spied = spy, True
            return super().command(i, view, state, target, v_r, w_r, obstacle_pts)

    pol = DeformPolicy(controller=Spy(DeformConfig()))
    rollout(deform_env.parallel_env(scenario="corridor", num_robots=4), pol, 0, hooks=[RecordActions(limit=steps)])
    out = {}
    for solver in ("ipopt", "fatrop"):
        try:
            mpc = UnicycleMPC(MPCConfig(solver=solver), 3)
        except Exception as e:  # plugin missing or not applicable
            out[solver] = {"error": str(e)[:200]}
            continue
        ts, ok = [], 0
        for x0, xr, ur, nb, planes in recorded:
            t0 = time.perf_counter()
            sol = mpc.solve(x0, xr, ur, nb, planes)
            ts.append(time.perf_counter() - t0)
            ok += sol.ok
        t = 1000.0 * np.asarray(ts)
        out[solver] = {"solves": len(t), "median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "success": ok}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300, help="measured control steps per run (after 20 warm-up steps)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--load", type=int, default=0, help="busy processes running beside the measurement (0: quiet)")
    ap.add_argument("--out", default=None, help="write the figures, stamped with the code version, to this JSON file")
    ap.add_argument("--robots", default="4,12,15", help="team sizes, comma-separated (default: 4,12,15)")
    ap.add_argument("--solvers", default=None, help="MPC solvers to time the team with, comma-separated, e.g. fatrop,ipopt (default: the default expert's)")
    args = ap.parse_args()
    if args.steps < 1 or args.load < 0:
        ap.error(f"--steps must be >= 1 and --load >= 0, got {args.steps} and {args.load}")
    sizes = team_sizes(args.robots)
    if not sizes:
        ap.error(f"--robots must be team sizes of at least 2, comma-separated, got {args.robots!r}")
    from deform_policies.deform import DeformConfig

    solvers = args.solvers.split(",") if args.solvers else [DeformConfig().mpc.solver]
    if not set(solvers) <= {"ipopt", "fatrop", "ipopt_stagewise"}:
        ap.error(f"--solvers must name ipopt, fatrop or ipopt_stagewise, comma-separated, got {args.solvers!r}")
    with busy(args.load):
        teams = [team_step_times(n, args.steps, workers=w, solver=sv) for n in sizes for sv in solvers for w in (1, 2)]
        plugins = mpc_plugin_times(args.steps)
    if args.out:
        from deform_env.provenance import provenance

        doc = {"provenance": provenance(2), "load": args.load, "steps": args.steps, "scenario": "obstacle_rich", "team": teams, "mpc": plugins}
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(doc, f, indent=1, default=str)
    if args.json:
        print(json.dumps({"team": teams, "mpc": plugins}))
        return
    print(f"load: {args.load} busy process(es) beside the measurement" if args.load else "load: none (quiet)")
    budget = {4: "8 / 15", 12: "-", 15: "50 / 100"}
    print("expert compute per control step on obstacle_rich (0.1 s period); workers: processes solving the MPCs")
    print(f"{'N':>3} {'solver':>7} {'workers':>7} {'median ms':>10} {'p95 ms':>9} {'budget':>9}  stages (median ms)")
    for r in teams:
        st = ", ".join(f"{k} {v:.2f}" for k, v in r["stages_ms"].items() if k != "total")
        print(f"{r['num_robots']:>3} {r['solver']:>7} {r['workers']:>7} {r['median_ms']:>10.1f} {r['p95_ms']:>9.1f} {budget.get(r['num_robots'], '-'):>9}  {st}")
    print("\nMPC solve time per robot (robot 0's problems from an N = 4 corridor episode)")
    for name, r in plugins.items():
        if "error" in r:
            print(f"  {name:<7} not available: {r['error']}")
        else:
            print(f"  {name:<7} median {r['median_ms']:.2f} ms, p95 {r['p95_ms']:.2f} ms, success {r['success']}/{r['solves']}")


if __name__ == "__main__":
    main()
