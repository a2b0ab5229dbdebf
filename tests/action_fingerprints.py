"""Fingerprints of every shipped policy's actions: ``python tests/action_fingerprints.py``.

For each shipped policy and each built-in scenario (seed 0, 4 robots) the script runs 200
control steps and hashes the actions the policy gave (float32, agent order, step by step)
with SHA-256; the Table II mode (``target_formation="triangle"`` on ``open``) is fingerprinted
too for the policies that have it.  ``--write FILE`` stores the fingerprints, ``--check FILE``
compares against stored ones and exits non-zero on any difference, naming each case.  A
restructuring that must not change behaviour is checked with it before and after.

The file holds one set per set of numerics (``"Haswell/AVX2"``: OpenBLAS's kernel and NumPy's
SIMD level, :func:`deform_env.provenance.numerics`).  Both follow the CPU (or
``OPENBLAS_CORETYPE`` and ``NPY_DISABLE_CPU_FEATURES``); two kernels round some dot products
differently in the last bit, NumPy's AVX-512 and AVX2 loops some sums and functions, and over 200
closed-loop steps that bit changes the actions of many policies.  The same code gave the
``SkylakeX/AVX-512`` set on an Intel Xeon, ``Haswell/AVX-512`` on an AMD EPYC with AVX-512 (the
machine set ``OPENBLAS_CORETYPE=Haswell``) and ``Haswell/AVX2`` on an AMD EPYC without it.
``--write`` and ``--check`` use the set of the numerics this process runs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys

STEPS = 200
POLICIES = ("deform", "deform-literal", "deform-released", "deform-no-reconfig", "deform-no-assign", "deform-no-refine", "deform-leader", "park", "quan",
            "convex-region", "orca", "path-follower", "random", "pretrained:corridor",
            "safe:pretrained:corridor", "pretrained:general", "pretrained:corridor-1", "pretrained:general-1")
TABLE2 = ("deform", "deform-literal", "deform-released", "deform-no-reconfig", "deform-no-assign", "deform-no-refine", "park", "quan", "convex-region", "orca")


def _make(key: str, target: str | None):
    try:
        from deform_env.registry import make_policy  # after the layering change
    except ImportError:  # pragma: no cover - the layout before it
        from deform_policies import make_policy
    if target is None:
        return make_policy(key)
    try:
        return make_policy(key, target_formation=target)
    except TypeError:  # pragma: no cover - the layout before it
        from deform_lab.paper_tables import TRANSITION_POLICIES

        return TRANSITION_POLICIES[key](target)


def fingerprint(case: tuple[str, str, str | None]) -> tuple[str, str]:
    key, scenario, target = case
    import deform_env

    sc = scenario
    if target is not None:
        from deform_env.scenarios import builtin_scenario

        sc = builtin_scenario("open").to_dict()
        sc["team"]["formation"] = "line"
    from deform_env.rollout import RecordActions, rollout

    rec = RecordActions(limit=STEPS)
    rollout(deform_env.parallel_env(scenario=sc, num_robots=4), _make(key, target), 0, hooks=[rec])
    return case_name(case), digest(rec.actions)


def case_name(case: tuple[str, str, str | None]) -> str:
    """The key of a case in the fingerprint file: ``policy|scenario[|target=...]``."""
    key, scenario, target = case
    return f"{key}|{scenario}" + (f"|target={target}" if target else "")


def digest(actions: list) -> str:
    """The fingerprint of the first :data:`STEPS` steps' actions (float32 ``(N, 2)`` each)."""
    import numpy as np

    h = hashlib.sha256()
    for a in actions[:STEPS]:
        h.update(np.ascontiguousarray(a, np.float32).tobytes())
    return h.hexdigest()


def kernel() -> str:
    """The numerics of this process, ``"Haswell/AVX2"`` (OpenBLAS kernel / NumPy SIMD,
    :func:`deform_env.provenance.numerics`): the key of its fingerprint set."""
    from deform_env.provenance import numerics

    return numerics()


def stored(path: str) -> dict[str, str]:
    """The fingerprints recorded for this process's numerics in ``path`` (empty if none)."""
    with open(path) as f:
        return json.load(f).get(kernel(), {})


def cases() -> list[tuple[str, str, str | None]]:
    from deform_env.scenarios import SCENARIO_NAMES

    out = [(p, s, None) for p in POLICIES for s in SCENARIO_NAMES]
    out += [(p, "open", "triangle") for p in TABLE2]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", default=None)
    ap.add_argument("--check", default=None)
    ap.add_argument("--workers", type=int, default=os.cpu_count())
    ap.add_argument("--only", default=None, help="only cases whose name contains this")
    a = ap.parse_args(argv)
    todo = cases()
    if a.only:
        todo = [c for c in todo if a.only in f"{c[0]}|{c[1]}"]
    from deform_env.parallel import parallel_map

    got = dict(parallel_map(fingerprint, todo, a.workers))
    if a.write:
        sets: dict[str, dict[str, str]] = {}
        if os.path.exists(a.write):  # other kernels' sets are kept
            with open(a.write) as f:
                sets = json.load(f)
        k = kernel()
        mine = sets.get(k, {}) if a.only else {}  # a subset updates this set, it does not replace it
        sets[k] = {**mine, **got}
        with open(a.write, "w") as f:
            json.dump(sets, f, indent=1, sort_keys=True)
        print(f"wrote {len(got)} fingerprints for numerics {k} to {a.write}")
    if a.check:
        want = stored(a.check)
        if not want:
            print(f"no fingerprints recorded for numerics {kernel()} in {a.check}: record them with --write at a commit known to act as the others")
            return 1
        missing = [k for k in got if k not in want]
        bad = [k for k in got if k in want and want[k] != got[k]]
        for k in bad:
            print(f"DIFFERENT: {k}")
        for k in missing:
            print(f"not recorded for numerics {kernel()}: {k}")
        print(f"{len(got) - len(bad) - len(missing)} of {len(got)} cases identical bit for bit (numerics {kernel()})"
              + (f", {len(missing)} not recorded" if missing else ""))
        return 1 if bad else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
