"""Recorded whole episodes of the env: ``python tests/env_episodes.py --check tests/data/env_episodes.json``.

Every case runs one whole episode of ``deform_env.parallel_env`` with actions that do not
depend on the env's code (a seeded random stream, a fixed action sequence with out-of-range
values, or a steering law on the observed look-ahead point) and hashes *everything* the env
returns with SHA-256: the observation, reward, termination, truncation and info dicts of every
step (keys, order, Python types and the exact bits of every number), ``state()``, the reset's
observations and infos, and the episode metrics of the last step.  A restructuring that must
leave the env's output unchanged, bit for bit, is checked with it before and after
(``--write FILE`` stores the digests, ``--check FILE`` compares and names each differing case).

The file's cases were recorded with one set of numerics (OpenBLAS kernel / NumPy SIMD level,
:func:`deform_env.provenance.numerics`).  Where another set rounds a metric differently in the
last bit, its cases are under ``"numerics"`` (``--write-numerics FILE`` records the cases that
differ here, for this machine's numerics); :func:`expected` gives the cases for the running one.

The cases cover N = 4 and 12, ``corridor`` and ``random_forest``, several seeds, collisions
(grinding along walls), clipped actions, sensor noise, per-robot rewards, a policy's own
formation target, termination on collision, and an episode that reaches the goal.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import struct
import sys
from typing import Any

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def _feed(h: Any, x: Any) -> None:
    """Feed ``x`` into hash ``h``: structure, key order, Python types and exact values."""
    t = type(x)
    h.update(t.__name__.encode() + b":")
    if isinstance(x, dict):
        h.update(str(len(x)).encode())
        for k, v in x.items():
            _feed(h, k)
            _feed(h, v)
    elif isinstance(x, (list, tuple)):
        h.update(str(len(x)).encode())
        for v in x:
            _feed(h, v)
    elif isinstance(x, np.ndarray):
        h.update(f"{x.dtype.str}{x.shape}".encode())
        h.update(np.ascontiguousarray(x).tobytes())
    elif isinstance(x, (bool, np.bool_)):
        h.update(b"1" if x else b"0")
    elif isinstance(x, (float, np.floating)):
        h.update(struct.pack("<d", float(x)))
    elif isinstance(x, (int, np.integer)):
        h.update(str(int(x)).encode())
    elif x is None or isinstance(x, str):
        h.update(repr(x).encode())
    else:  # pragma: no cover - a new kind of value in the env's output
        raise TypeError(f"cannot fingerprint a {t.__name__}: {x!r}")


def _plain(x: Any) -> Any:
    """JSON-friendly copy (floats as their exact repr) of an episode summary."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, float):
        return repr(x)
    return x


def _steer(env, obs: dict) -> dict:
    """Head for the observed look-ahead point at full speed (a law outside the env's code)."""
    sl = env.layout.slices["lookahead_rel"]
    out = {}
    for a in env.agents:
        lx, ly = (float(v) for v in obs[a][sl])
        out[a] = np.array([1.0, np.clip(1.5 * np.arctan2(ly, lx), -1.0, 1.0)], np.float32)
    return out


#: (name, env kwargs, seed, action kind)
CASES: list[tuple[str, dict, int, str]] = []
for _scenario in ("corridor", "random_forest"):
    for _n in (4, 12):
        for _seed in (0, 3):
            for _kind in ("random", "fixed"):
                CASES.append((f"{_scenario}|N{_n}|seed{_seed}|{_kind}", {"scenario": _scenario, "num_robots": _n, "max_cycles": 120}, _seed, _kind))
CASES += [
    ("corridor|N4|seed1|steer|goal", {"scenario": "corridor", "num_robots": 4}, 1, "steer"),
    ("open|N12|seed2|steer|own", {"scenario": "open", "num_robots": 12, "max_cycles": 200}, 2, "steer+own"),
    ("corridor|N4|seed5|fixed|noise", {"scenario": "corridor", "num_robots": 4, "max_cycles": 80, "noise": True}, 5, "fixed"),
    ("random_forest|N4|seed4|fixed|per_robot|stop", {"scenario": "random_forest", "num_robots": 4, "max_cycles": 300, "per_robot": True, "terminate_on_collision": True}, 4, "fixed"),
]


def _make_env(kw: dict):
    import deform_env
    from deform_env.rewards import RewardConfig
    from deform_env.sensors import DepthCameraConfig, LidarConfig

    kw = dict(kw)
    if kw.pop("noise", False):
        kw["lidar"], kw["depth"] = LidarConfig(noise_std=0.02), DepthCameraConfig(noise_std=0.03)
    if kw.pop("per_robot", False):
        kw["rewards"] = RewardConfig(per_robot=True, w_collision=2.0)
    return deform_env.parallel_env(**kw)


def run_case(case: tuple[str, dict, int, str], make_env=None) -> dict:
    """One whole episode of ``case``: ``{"digest", "steps", "episode"}``."""
    name, kw, seed, kind = case
    env = (make_env or _make_env)(kw)
    h = hashlib.sha256()
    obs, infos = env.reset(seed=seed)
    _feed(h, (obs, infos, env.state()))
    rng = np.random.default_rng(1000 + seed)
    k, last = 0, None
    while env.agents:
        if kind == "random":
            acts = {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents}
        elif kind == "fixed":  # turns and speeds by a fixed law, some out of range (clipped)
            acts = {a: np.array([1.2 * np.cos(0.05 * k + i), 1.3 * np.sin(0.07 * k + 0.5 * i)], np.float32) for i, a in enumerate(env.agents)}
        else:
            acts = _steer(env, obs)
            if kind == "steer+own":
                p = env.world.positions
                env.set_intended_formation(p + 0.1 * np.sin(k + np.arange(len(p)))[:, None], "own", ["formation"] * len(p))
        obs, rew, term, trunc, infos = env.step(acts)
        _feed(h, (obs, rew, term, trunc, infos, env.state()))
        last = infos
        k += 1
    episode = next(iter(last.values()))["episode"]
    return {"digest": h.hexdigest(), "steps": k, "episode": _plain(episode)}


def expected(data: dict) -> dict[str, dict]:
    """The recorded cases for the running numerics: the file's cases, with those recorded under
    ``data["numerics"][numerics()]`` in their place."""
    from deform_env.provenance import numerics

    base = {k: v for k, v in data.items() if k != "numerics"}
    return {**base, **data.get("numerics", {}).get(numerics(), {})}


def main() -> int:
    from deform_env.provenance import numerics

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", metavar="FILE", help="record every case (the other numerics' cases are dropped: record them again there)")
    g.add_argument("--write-numerics", metavar="FILE", help="record, for this machine's numerics, the cases that differ from FILE's")
    g.add_argument("--check", metavar="FILE")
    args = ap.parse_args()
    got = {c[0]: run_case(c) for c in CASES}
    if args.write:
        with open(args.write, "w") as f:
            json.dump(got, f, indent=1)
        print(f"wrote {len(got)} episodes to {args.write}")
        return 0
    if args.write_numerics:
        with open(args.write_numerics) as f:
            data = json.load(f)
        base = {k: v for k, v in data.items() if k != "numerics"}
        diff = {k: v for k, v in got.items() if base.get(k) != v}
        data.setdefault("numerics", {})[numerics()] = diff
        with open(args.write_numerics, "w") as f:
            json.dump(data, f, indent=1)
        print(f"wrote {len(diff)} of {len(got)} episodes for numerics {numerics()} to {args.write_numerics} (the others equal the file's)")
        return 0
    with open(args.check) as f:
        want = expected(json.load(f))
    bad = [k for k in want if got.get(k) != want[k]]
    for k in bad:
        print(f"DIFFERS: {k}")
    print(f"{len(want) - len(bad)} of {len(want)} episodes identical (numerics {numerics()})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
