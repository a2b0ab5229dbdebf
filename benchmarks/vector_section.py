"""The **vector** section of ``benchmarks/env_throughput.py``: ``deform_env.vector.VectorFormationEnv``
beside VMAS ``navigation`` at B = 1, 64, 1 024 and 4 096 worlds, and the trigonometry floor
(see that script's docstring)."""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable

import numpy as np
from interleave import interleave

__all__ = ["trig_floor", "vector_section"]


def vector_runner(b: int, metrics: bool, threads: int, seed: int = 0, vmas_sensing: bool = False, dynamics: str = "pymunk",
                  ray_directions: str = "exact") -> Callable[[int], float]:
    """``vmas_sensing``: VMAS navigation's sensing instead of ours (a 12-ray lidar, no camera);
    ``dynamics``: the env's (``"kinematic"``: the compiled stand-in for pymunk);
    ``ray_directions``: the env's (``"rotated"``: no trigonometry per ray)."""
    from deform_env.sensors import DepthCameraConfig, LidarConfig
    from deform_env.vector import VectorFormationEnv

    kw = {"lidar": LidarConfig(num_rays=12), "depth": DepthCameraConfig(enabled=False)} if vmas_sensing else {}
    if dynamics != "pymunk":
        kw["dynamics"] = dynamics
    if ray_directions != "exact":
        kw["ray_directions"] = ray_directions
    venv = VectorFormationEnv(b, scenario="corridor", num_robots=4, metrics=metrics, threads=threads, **kw)
    venv.reset(seed=seed)
    pool = np.random.default_rng(seed).uniform(-1, 1, (8, b, 4, 2)).astype(np.float32)
    state = {"k": 0}

    def run(steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            venv.step(pool[state["k"] % 8])
            state["k"] += 1
        return time.perf_counter() - t0

    return run


def vmas_runner(b: int, seed: int = 0) -> Callable[[int], float]:
    import torch
    import vmas

    env = vmas.make_env("navigation", num_envs=b, device="cpu", continuous_actions=True, n_agents=4, seed=seed)
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    pool = [[torch.rand((b, 2), generator=gen) * 2 - 1 for _ in env.agents] for _ in range(8)]
    state = {"k": 0}

    def run(steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, dones, _ = env.step(pool[state["k"] % 8])
            state["k"] += 1
            if bool(dones.any()):  # VMAS resets by hand: the ended worlds
                for i in torch.nonzero(dones).flatten().tolist():
                    env.reset_at(i)
        return time.perf_counter() - t0

    return run


def vector_section(rounds: int, tiny: bool, torch_threads: int) -> dict:
    """Per B, two groups interleaved on their own: torch on one thread, and on ``torch_threads``
    (its default unless given); in each group ours runs on as many threads as torch (numba's
    threads of the vector env's compiled step, ``threads=``), so each ratio compares the same
    cores."""
    import numba
    import torch

    sizes = (1, 8) if tiny else (1, 64, 1024, 4096)
    groups = [1] if torch_threads == 1 else [1, torch_threads]
    ours_threads = {f"torch{th}": min(th, numba.config.NUMBA_NUM_THREADS) for th in groups}
    out: dict = {"sizes": list(sizes), "torch_threads": groups, "deform_threads": ours_threads, "results": {}}
    for b in sizes:
        steps = max(6, min(2000, 40_000 // b)) if not tiny else 20
        res_b = {}
        for th in groups:
            torch.set_num_threads(th)
            mine = ours_threads[f"torch{th}"]
            runners = {"deform_metrics_off": vector_runner(b, False, mine), f"vmas_navigation_torch{th}": vmas_runner(b),
                       "deform_lidar12_metrics_off": vector_runner(b, False, mine, vmas_sensing=True),
                       "deform_kinematic_metrics_off": vector_runner(b, False, mine, dynamics="kinematic"),
                       "deform_kinematic_lidar12_metrics_off": vector_runner(b, False, mine, vmas_sensing=True, dynamics="kinematic"),
                       "deform_rotated_metrics_off": vector_runner(b, False, mine, ray_directions="rotated"),
                       "deform_kinematic_rotated_metrics_off": vector_runner(b, False, mine, dynamics="kinematic", ray_directions="rotated")}
            if th == 1:
                runners["deform_metrics_on"] = vector_runner(b, True, 1)
            for r in runners.values():
                r(2)
            res = interleave(runners, dict.fromkeys(runners, steps), rounds, dict.fromkeys(runners, max(1, steps // 5)))
            for v in res.values():
                v["env_steps_per_s"] = v["median"] * b
                v["robot_steps_per_s"] = v["median"] * b * 4
                v["p95_us_per_world_step"] = v["p95_us"] / b
            res[f"ratio_vs_vmas_torch{th}"] = res["deform_metrics_off"]["env_steps_per_s"] / res[f"vmas_navigation_torch{th}"]["env_steps_per_s"]
            res[f"ratio_lidar12_vs_vmas_torch{th}"] = res["deform_lidar12_metrics_off"]["env_steps_per_s"] / res[f"vmas_navigation_torch{th}"]["env_steps_per_s"]
            for tag in ("kinematic", "kinematic_lidar12", "rotated", "kinematic_rotated"):
                res[f"ratio_{tag}_vs_vmas_torch{th}"] = res[f"deform_{tag}_metrics_off"]["env_steps_per_s"] / res[f"vmas_navigation_torch{th}"]["env_steps_per_s"]
            res_b[f"torch{th}"] = res
            del runners  # this group's worlds, before the next group builds its own
            gc.collect()
        out["results"][f"B{b}"] = res_b
    out["trig_floor"] = trig_floor()
    return out


def trig_floor(reps: int = 20000) -> dict:
    """What the exact ray directions alone cost: the ``cos`` and ``sin`` of one world's 4 x 136
    ray angles (numba's, the C library's, as the ray cast computes them), us per world-step, and
    the env-steps/s one thread could not exceed were that the whole step."""
    import numba

    @numba.njit(cache=False)
    def _trig(a):  # pragma: no cover - compiled
        s = 0.0
        for i in range(a.shape[0]):
            s += np.cos(a[i]) + np.sin(a[i])
        return s

    a = np.random.default_rng(0).uniform(-np.pi, np.pi, 4 * 136)
    _trig(a)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps // 5):
            _trig(a)
        times.append((time.perf_counter() - t0) / (reps // 5))
    us = statistics.median(times) * 1e6
    return {"rays_per_world": 4 * 136, "us_per_world_step": us, "env_steps_per_s_one_thread_at_most": 1e6 / us}
