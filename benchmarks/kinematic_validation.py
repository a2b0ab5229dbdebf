"""The kinematic dynamics against pymunk on recorded episodes: identical without contacts, and how
close with them.

Each case runs an episode on pymunk (``deform_env.parallel_env``, the default dynamics) with
a seeded policy, records its actions, and replays them open loop on ``dynamics="kinematic"``
from the same seed.  Per case it writes one row: the steps, the first step at which a robot
touched something on pymunk, the first step at which the two dynamics' poses differ (None:
never), the largest position and heading gaps over the episode, the collision events of each,
and for an episode without contacts whether every observation, reward, termination and info
was the same bit for bit.  Policies: ``forward`` (full speed, a seeded random turn rate, so
robots run into walls and each other) and ``steer`` (full speed toward the observed look-ahead
point: the team follows the guidance path, touching little).

Usage::

    python benchmarks/kinematic_validation.py [--seeds 700:710] [--steps 300] [--out FILE.jsonl] [--reuse]

``--out`` appends one JSON row per case, stamped with the code version; ``--reuse`` skips the
cases the file already holds for this code version.  A summary is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time

import numpy as np

CASES = (("corridor", 4), ("obstacle_rich", 5), ("open", 12), ("random_corridor", 4), ("random_forest", 4), ("random_maze", 4),
         ("random_funnel", 4))
POLICIES = ("forward", "steer")


def _actions(policy: str, env, obs: dict, rng: np.random.Generator) -> dict:
    if policy == "forward":
        return {a: np.array([1.0, rng.uniform(-0.4, 0.4)], np.float32) for a in env.agents}
    sl = env.layout.slices["lookahead_rel"]
    out = {}
    for a in env.agents:
        rel = obs[a][sl]
        out[a] = np.array([1.0, np.clip(1.5 * np.arctan2(rel[1], rel[0]), -1, 1)], np.float32)
    return out


def run_case(scenario: str, n: int, seed: int, policy: str, steps: int) -> dict:
    """One row (see the module docstring)."""
    import deform_env

    ref = deform_env.parallel_env(scenario=scenario, num_robots=n)
    kin = deform_env.parallel_env(scenario=scenario, num_robots=n, dynamics="kinematic")
    o_ref, i_ref = ref.reset(seed=seed)
    o_kin, i_kin = kin.reset(seed=seed)
    same = pickle.dumps((o_ref, i_ref)) == pickle.dumps((o_kin, i_kin))
    rng = np.random.default_rng(seed)
    first_contact = first_diff = None
    dp = dh = 0.0
    events = [0, 0]
    t = 0
    for t in range(steps):
        if not ref.agents:
            break
        act = _actions(policy, ref, o_ref, rng)
        out_ref = ref.step(act)
        out_kin = kin.step(act)
        o_ref = out_ref[0]
        same = same and pickle.dumps(out_ref) == pickle.dumps(out_kin)
        p_ref, h_ref = ref.pose
        p_kin, h_kin = kin.pose
        if first_contact is None and any(i["in_contact"] or i["collisions"]["obstacle"] or i["collisions"]["robot"] for i in out_ref[4].values()):
            first_contact = t
        if first_diff is None and not (np.array_equal(p_ref, p_kin) and np.array_equal(h_ref, h_kin)):
            first_diff = t
        dp = max(dp, float(np.abs(p_ref - p_kin).max()))
        dh = max(dh, float(np.abs((h_ref - h_kin + np.pi) % (2 * np.pi) - np.pi).max()))
        events[0] += sum(i["collisions"]["obstacle"] + i["collisions"]["robot"] for i in out_ref[4].values())
        events[1] += sum(i["collisions"]["obstacle"] + i["collisions"]["robot"] for i in out_kin[4].values())
    return {"scenario": scenario, "num_robots": n, "seed": seed, "policy": policy, "steps": t + 1, "first_contact": first_contact,
            "first_difference": first_diff, "max_position_gap_m": dp, "max_heading_gap_rad": dh, "events_pymunk": events[0],
            "events_kinematic": events[1], "all_outputs_equal": bool(same)}


def summary(rows: list[dict]) -> dict:
    """The figures the README quotes, from the rows."""
    free = [r for r in rows if r["first_contact"] is None]
    touched = [r for r in rows if r["first_contact"] is not None]
    early = [r for r in touched if r["first_difference"] is not None and r["first_difference"] < r["first_contact"]]
    gaps = sorted(r["max_position_gap_m"] for r in touched)
    return {
        "cases": len(rows),
        "without_contact": len(free),
        "without_contact_identical": sum(r["first_difference"] is None and r["all_outputs_equal"] for r in free),
        "with_contact": len(touched),
        "with_contact_differing_before_the_first_contact": len(early),
        "with_contact_max_position_gap_m": gaps[-1] if gaps else None,
        "with_contact_median_position_gap_m": float(np.median(gaps)) if gaps else None,
        "with_contact_max_heading_gap_rad": max((r["max_heading_gap_rad"] for r in touched), default=None),
        "with_contact_same_event_count": sum(r["events_pymunk"] == r["events_kinematic"] for r in touched),
        "with_contact_max_event_count_gap": max((abs(r["events_pymunk"] - r["events_kinematic"]) for r in touched), default=None),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="700:710", help="a range lo:hi of reset seeds")
    ap.add_argument("--steps", type=int, default=300, help="steps per episode at most")
    ap.add_argument("--out", default=None, help="append the rows (JSON lines, stamped with the code version) to this file")
    ap.add_argument("--reuse", action="store_true", help="skip the cases --out already holds for this code version")
    args = ap.parse_args()
    try:
        lo, hi = (int(x) for x in args.seeds.split(":"))
    except ValueError:
        ap.error(f"--seeds must be lo:hi, got {args.seeds!r}")
    if args.reuse and not args.out:
        ap.error("--reuse needs --out")
    from deform_env.provenance import code_version

    version = code_version()
    done: dict[tuple, dict] = {}
    if args.reuse and os.path.exists(args.out):
        with open(args.out) as f:
            for line in f:
                r = json.loads(line)
                if r.get("code_version") == version:
                    done[(r["scenario"], r["num_robots"], r["seed"], r["policy"])] = r
    rows = []
    todo = [(sc, n, s, p) for sc, n in CASES for s in range(lo, hi) for p in POLICIES]
    t0 = time.perf_counter()
    for k, key in enumerate(todo):
        if key in done:
            rows.append(done[key])
            continue
        row = {**run_case(*key, args.steps), "code_version": version}
        rows.append(row)
        if args.out:
            os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
            with open(args.out, "a") as f:
                f.write(json.dumps(row) + "\n")
        print(f"[{k + 1}/{len(todo)}] {key[0]} N={key[1]} seed {key[2]} {key[3]}: first contact {row['first_contact']}, "
              f"first difference {row['first_difference']}, gap {row['max_position_gap_m']:.2e} m ({time.perf_counter() - t0:.0f} s)",
              file=sys.stderr, flush=True)
    print(json.dumps(summary(rows), indent=1))


if __name__ == "__main__":
    main()
