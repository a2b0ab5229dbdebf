"""The **single** section of ``benchmarks/env_throughput.py``: ``deform_env.parallel_env`` beside
MPE2's ``simple_spread`` at N = 4, 12 and 50 (see that script's docstring)."""

from __future__ import annotations

import os

from interleave import interleave, numba_thread_count
from profiles import profile_steps
from pz_runner import pz_runner
from single_baseline import BaselineSingle

__all__ = ["mpe2_simple_spread", "single_section", "world"]

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this checkout (its deform_env)


def mpe2_simple_spread():
    """``(name, module)`` of the newest ``simple_spread`` the installed MPE2 has."""
    import importlib

    for v in (4, 3):
        try:
            return f"simple_spread_v{v}", importlib.import_module(f"mpe2.simple_spread_v{v}")
        except ImportError:
            continue
    raise ImportError("mpe2 has neither simple_spread_v4 nor simple_spread_v3; install the dev extra (pip install -e '.[dev]')")


def world(n: int) -> str:
    """The single env's scenario at N robots: ``open`` from N = 50 on, else ``corridor``."""
    return "open" if n >= 50 else "corridor"


def single_section(steps: int, rounds: int, tiny: bool, baseline: str | None = None, profile: bool = False) -> dict:
    """Our single env beside MPE2 at each N (and, given ``baseline``, a directory of another
    checkout's packages, that checkout's env at each N on the defaults, in a child process;
    given ``profile``, a cProfile of our env's steps at the largest N on the defaults)."""
    import deform_env

    name, spread = mpe2_simple_spread()
    sizes = (4,) if tiny else (4, 12, 50)
    runners, budget, chunk, robots, children = {}, {}, {}, {}, {}
    try:  # the children end whatever happens
        runners[f"mpe2_{name}_N3"] = pz_runner(spread.parallel_env())
        robots[f"mpe2_{name}_N3"] = 3
        for n in sizes:
            scen = world(n)
            runners[f"mpe2_{name}_N{n}"] = pz_runner(spread.parallel_env(N=n))
            runners[f"deform_{scen}_N{n}"] = pz_runner(deform_env.parallel_env(scenario=scen, num_robots=n))
            robots[f"mpe2_{name}_N{n}"] = robots[f"deform_{scen}_N{n}"] = n
            if baseline:
                # that commit's env and this checkout's, each in a child process of its own (a child
                # timed against the parent ran 1.5x slower than against a child of the same code),
                # a chunk of theirs beside each of ours, with the same pooled actions
                for who, pkgs in (("head", _ROOT), ("baseline", baseline)):
                    children[f"{who}_{scen}_N{n}"] = runners[f"{who}_{scen}_N{n}"] = BaselineSingle(pkgs, scen, n)
                    robots[f"{who}_{scen}_N{n}"] = n
        if 50 in sizes:  # the same env on both cores (threads=2), on the kinematic dynamics and with rotated ray directions
            # lazy_infos: the loop reads no infos, so with it on they are never built
            for tag, kw in (("threads2", {"threads": 2}), ("kinematic", {"dynamics": "kinematic"}), ("kinematic_threads2", {"dynamics": "kinematic", "threads": 2}),
                            ("lazy_infos", {"lazy_infos": True}), ("kinematic_lazy_infos", {"dynamics": "kinematic", "lazy_infos": True}),
                            ("rotated", {"ray_directions": "rotated"}),
                            ("kinematic_lazy_infos_rotated", {"dynamics": "kinematic", "lazy_infos": True, "ray_directions": "rotated"})):
                if kw.get("threads", 1) <= numba_thread_count():
                    runners[f"deform_open_N50_{tag}"] = pz_runner(deform_env.parallel_env(scenario="open", num_robots=50, **kw))
                    robots[f"deform_open_N50_{tag}"] = 50
        for k in runners:
            n = robots[k]
            budget[k] = steps if n <= 4 else max(100, steps // (2 if n <= 12 else 10))
            chunk[k] = max(10, budget[k] // 10)
            runners[k](20)  # warm-up: numba compilation, caches
        # every N = 50 variant against the defaults in the same pass (and lazy infos against their dynamics' own)
        compare = [(k, "deform_open_N50") for k in runners if k.startswith("deform_open_N50_")]
        if "deform_open_N50_kinematic_lazy_infos" in runners:
            compare.append(("deform_open_N50_kinematic_lazy_infos", "deform_open_N50_kinematic"))
        if "deform_open_N50_kinematic_lazy_infos_rotated" in runners:
            compare.append(("deform_open_N50_kinematic_lazy_infos_rotated", "deform_open_N50_kinematic_lazy_infos"))
        res = interleave(runners, budget, rounds, chunk, {k: k.replace("baseline_", "head_", 1) for k in children if k.startswith("baseline_")},
                         compare)
        if profile:  # after the timing, so that it cannot disturb it
            key = f"deform_{world(sizes[-1])}_N{sizes[-1]}"
            prof = {"env": key, **profile_steps(runners[key], budget[key])}
    finally:
        for c in children.values():
            c.close()
    for k, v in res.items():
        v["num_robots"] = robots[k]
        v["robot_steps_per_s"] = v["median"] * robots[k]
    ratios = {f"N{n}": res[f"deform_{world(n)}_N{n}"]["median"] / res[f"mpe2_{name}_N{n}"]["median"] for n in sizes}
    ratios["N4_vs_mpe2_N3"] = res["deform_corridor_N4"]["median"] / res[f"mpe2_{name}_N3"]["median"]
    for k in res:
        if k.startswith("deform_open_N50_"):
            ratios[k.removeprefix("deform_open_")] = res[k]["median"] / res[f"mpe2_{name}_N50"]["median"]
    out = {"peer": f"mpe2_{name}", "results": res, "ratios": ratios}
    if profile:
        out["profile"] = prof
    if baseline:
        out["baseline"] = baseline
        out["baseline_modules"] = {k: c.modules["deform_env"] for k, c in children.items()}
        # each baseline chunk ran right after one of this checkout's child of the same size: the
        # median of the pairs' time ratios (theirs over ours), and the ratio of the two medians
        out["ratios_vs_baseline"] = {f"N{n}": res[f"baseline_{world(n)}_N{n}"]["paired_ratio"] for n in sizes}
        out["median_ratios_vs_baseline"] = {f"N{n}": res[f"head_{world(n)}_N{n}"]["median"]
                                            / res[f"baseline_{world(n)}_N{n}"]["median"] for n in sizes}
    return out
