"""Simulation throughput beside its peers, in one run: the single env against PettingZoo MPE2's
``simple_spread``, the vector env against VMAS ``navigation``, and PPO on both vector adapters.

Sections (``--sections single,vector,ppo``, all by default):

* **single**: env-steps/s of ``deform_env.parallel_env`` (both sensors: 72 lidar + 64 depth
  rays per robot; the episode metrics on, as always) at N = 4 and 12 (``corridor``) and 50
  (``open``), and of MPE2 ``simple_spread`` at the same N and at its default N = 3.  MPE2
  renamed the env in 1.2 (``simple_spread_v4``; ``simple_spread_v3`` before): the newest the
  installed MPE2 has is used, and its name is printed.  Random actions from a pool of 256 joint
  actions drawn before timing; episodes reset as they end (reset cost included at each env's
  natural episode length).  At N = 50 the same env is also timed with ``threads=2`` (the ray
  cast and the closest library shape side by side), with ``dynamics="kinematic"`` and with both.
  ``--single-baseline-commit SHA`` also times that commit's env and this checkout's at each N on
  the defaults, each in a child process, a chunk of theirs right after each of ours
  (``ratios_vs_baseline``: the median over the chunk pairs of their time over ours, a code
  change's effect whatever the machine's speed that day).  ``--single-profile`` then runs our
  env at the largest N under cProfile (``profile``: the functions with the most time of their
  own, per step; :mod:`profiles`).
* **vector**: env-steps/s (and robot-steps/s) of ``deform_env.vector.VectorFormationEnv``
  (``corridor``, N = 4, both sensors; metrics off and on) against VMAS ``navigation`` (4 agents
  with 12-ray lidar, CPU, continuous actions) at B = 1, 64, 1024 and 4096 worlds, in two groups:
  torch on one thread beside ours on one, and torch on its default (2 here) beside ours on as
  many (the vector env's ``threads``).  Ours is also measured with VMAS's sensing
  (``deform_lidar12_metrics_off``: a 12-ray lidar, no camera), to show what the rays cost, and
  on ``dynamics="kinematic"`` (``deform_kinematic_*``: the robot model in one compiled call
  instead of pymunk).  ``trig_floor``: what the exact ``cos`` and ``sin`` of one world's ray
  directions alone cost, the bound they put on a thread's env-steps/s.  The work per world differs: ours casts 136 rays per robot and steps a pymunk
  space with 5 sub-steps; VMAS casts 12 and integrates its own simple physics in torch.  VMAS runs on torch,
  whose default thread count and single thread give very different figures on a busy machine:
  both are measured.
* **ppo**: SB3 PPO with the same network and hyper-parameters (``PPOSettings``) on today's
  ``PettingZooVecEnv`` (env copies stepped one after another) and on ``VectorVecEnv``
  (``--ppo-copies`` worlds stepped together, on ``--ppo-threads`` threads, 2 as in ``deform
  train ppo``; and the same on ``dynamics="kinematic"``): robot-steps/s of rollout collection alone and of
  end-to-end training (collection plus the update), and the update's share.  torch runs on one
  thread for every engine unless ``--ppo-torch-threads`` says otherwise (0: as ``deform train
  ppo`` runs: torch's own default, 2 here, for the copies, the baseline and the vector engines'
  updates, and one thread for the vector engines' rollouts).  ``--ppo-baseline
  DIR`` also times ``PettingZooVecEnv`` of another checkout (e.g. the commit before the speed
  work) in a child process, interleaved round by round.

Every figure interleaves the measured things in rounds so machine noise hits them alike; each
round's time is split into chunks, and the median and 95th percentile over the chunks are
printed (steps/s at the median, step time at p95).  Quote ratios measured in the same run.

Usage::

    python benchmarks/env_throughput.py [--steps 3000] [--rounds 3] [--sections single,vector,ppo] [--json] [--tiny] [--load K] [--out FILE]

``--load K`` runs K busy processes (one core each) beside the measurement, to read the same
figures under load.  ``--tiny`` shrinks every section (B up to 8, a few hundred steps) for a smoke test.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import statistics
import sys
import time
from collections.abc import Callable

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the benchmarks' own modules, however this file is loaded
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this checkout (its deform_env)
from busy import busy  # noqa: E402
from ppo_baseline import FILING_COMMIT, BaselinePPO, baseline_packages, remove_baseline  # noqa: E402
from profiles import profile_steps, profile_update  # noqa: E402
from pz_runner import pz_runner as _pz_runner  # noqa: E402
from single_baseline import BaselineSingle  # noqa: E402


def _stats(chunks: list[tuple[int, float]]) -> dict:
    """``{"median": steps/s, "p95_us": step time at the 95th percentile, "chunks": k}`` of (steps, seconds) chunks."""
    per_step = sorted(t / n for n, t in chunks)
    rates = [n / t for n, t in chunks]
    p95 = per_step[min(len(per_step) - 1, int(np.ceil(0.95 * len(per_step))) - 1)]
    return {"median": statistics.median(rates), "p95_us": p95 * 1e6, "chunks": len(chunks)}


def mpe2_simple_spread():
    """``(name, module)`` of the newest ``simple_spread`` the installed MPE2 has."""
    import importlib

    for v in (4, 3):
        try:
            return f"simple_spread_v{v}", importlib.import_module(f"mpe2.simple_spread_v{v}")
        except ImportError:
            continue
    raise ImportError("mpe2 has neither simple_spread_v4 nor simple_spread_v3; install the dev extra (pip install -e '.[dev]')")


def _interleave(runners: dict[str, Callable[[int], float]], budget: dict[str, int], rounds: int, chunk: dict[str, int],
                pairs: dict[str, str] | None = None) -> dict[str, dict]:
    """Each runner for ``budget[name]`` steps per round in chunks, the rounds interleaved.

    ``pairs``: ``{other: ours}``; ``other`` then runs no chunks of its own, but one of the same
    size beside each of ``ours`` (after it, then before the next, in turn), and its stats get
    ``paired_ratio``, the median over those pairs of its chunk's time over ours (chunk pairs a
    few ms apart see the same machine)."""
    pairs = pairs or {}
    partner = {ours: other for other, ours in pairs.items()}
    chunks: dict[str, list] = {k: [] for k in runners}
    for _ in range(rounds):
        for name, run in runners.items():
            if name in pairs:
                continue
            left = budget[name]
            k = 0
            while left > 0:
                c = min(chunk[name], left)
                if name in partner and k % 2:  # the pair's order alternates, so neither is always first
                    chunks[partner[name]].append((c, runners[partner[name]](c)))
                    chunks[name].append((c, run(c)))
                else:
                    chunks[name].append((c, run(c)))
                    if name in partner:
                        chunks[partner[name]].append((c, runners[partner[name]](c)))
                left -= c
                k += 1
    out = {k: _stats(v) for k, v in chunks.items()}
    for other, ours in pairs.items():
        out[other]["paired_ratio"] = statistics.median(t / u for (_, t), (_, u) in zip(chunks[other], chunks[ours]))
    return out


# ---------------------------------------------------------------------------------- single
def _world(n: int) -> str:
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
        runners[f"mpe2_{name}_N3"] = _pz_runner(spread.parallel_env())
        robots[f"mpe2_{name}_N3"] = 3
        for n in sizes:
            scen = _world(n)
            runners[f"mpe2_{name}_N{n}"] = _pz_runner(spread.parallel_env(N=n))
            runners[f"deform_{scen}_N{n}"] = _pz_runner(deform_env.parallel_env(scenario=scen, num_robots=n))
            robots[f"mpe2_{name}_N{n}"] = robots[f"deform_{scen}_N{n}"] = n
            if baseline:
                # that commit's env and this checkout's, each in a child process of its own (a child
                # timed against the parent ran 1.5x slower than against a child of the same code),
                # a chunk of theirs beside each of ours, with the same pooled actions
                for who, pkgs in (("head", _ROOT), ("baseline", baseline)):
                    children[f"{who}_{scen}_N{n}"] = runners[f"{who}_{scen}_N{n}"] = BaselineSingle(pkgs, scen, n)
                    robots[f"{who}_{scen}_N{n}"] = n
        if 50 in sizes:  # the same env on both cores (threads=2) and on the kinematic dynamics
            for tag, kw in (("threads2", {"threads": 2}), ("kinematic", {"dynamics": "kinematic"}), ("kinematic_threads2", {"dynamics": "kinematic", "threads": 2})):
                if kw.get("threads", 1) <= _numba_threads():
                    runners[f"deform_open_N50_{tag}"] = _pz_runner(deform_env.parallel_env(scenario="open", num_robots=50, **kw))
                    robots[f"deform_open_N50_{tag}"] = 50
        for k in runners:
            n = robots[k]
            budget[k] = steps if n <= 4 else max(100, steps // (2 if n <= 12 else 10))
            chunk[k] = max(10, budget[k] // 10)
            runners[k](20)  # warm-up: numba compilation, caches
        res = _interleave(runners, budget, rounds, chunk, {k: k.replace("baseline_", "head_", 1) for k in children if k.startswith("baseline_")})
        if profile:  # after the timing, so that it cannot disturb it
            key = f"deform_{_world(sizes[-1])}_N{sizes[-1]}"
            prof = {"env": key, **profile_steps(runners[key], budget[key])}
    finally:
        for c in children.values():
            c.close()
    for k, v in res.items():
        v["num_robots"] = robots[k]
        v["robot_steps_per_s"] = v["median"] * robots[k]
    ratios = {f"N{n}": res[f"deform_{_world(n)}_N{n}"]["median"] / res[f"mpe2_{name}_N{n}"]["median"] for n in sizes}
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
        out["ratios_vs_baseline"] = {f"N{n}": res[f"baseline_{_world(n)}_N{n}"]["paired_ratio"] for n in sizes}
        out["median_ratios_vs_baseline"] = {f"N{n}": res[f"head_{_world(n)}_N{n}"]["median"]
                                            / res[f"baseline_{_world(n)}_N{n}"]["median"] for n in sizes}
    return out


# ---------------------------------------------------------------------------------- vector
def _numba_threads() -> int:
    import numba

    return numba.config.NUMBA_NUM_THREADS


def _vector_runner(b: int, metrics: bool, threads: int, seed: int = 0, vmas_sensing: bool = False, dynamics: str = "pymunk") -> Callable[[int], float]:
    """``vmas_sensing``: VMAS navigation's sensing instead of ours (a 12-ray lidar, no camera);
    ``dynamics``: the env's (``"kinematic"``: the compiled stand-in for pymunk)."""
    from deform_env.sensors import DepthCameraConfig, LidarConfig
    from deform_env.vector import VectorFormationEnv

    kw = {"lidar": LidarConfig(num_rays=12), "depth": DepthCameraConfig(enabled=False)} if vmas_sensing else {}
    if dynamics != "pymunk":
        kw["dynamics"] = dynamics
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


def _vmas_runner(b: int, seed: int = 0) -> Callable[[int], float]:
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
            runners = {"deform_metrics_off": _vector_runner(b, False, mine), f"vmas_navigation_torch{th}": _vmas_runner(b),
                       "deform_lidar12_metrics_off": _vector_runner(b, False, mine, vmas_sensing=True),
                       "deform_kinematic_metrics_off": _vector_runner(b, False, mine, dynamics="kinematic"),
                       "deform_kinematic_lidar12_metrics_off": _vector_runner(b, False, mine, vmas_sensing=True, dynamics="kinematic")}
            if th == 1:
                runners["deform_metrics_on"] = _vector_runner(b, True, 1)
            for r in runners.values():
                r(2)
            res = _interleave(runners, dict.fromkeys(runners, steps), rounds, dict.fromkeys(runners, max(1, steps // 5)))
            for v in res.values():
                v["env_steps_per_s"] = v["median"] * b
                v["robot_steps_per_s"] = v["median"] * b * 4
                v["p95_us_per_world_step"] = v["p95_us"] / b
            res[f"ratio_vs_vmas_torch{th}"] = res["deform_metrics_off"]["env_steps_per_s"] / res[f"vmas_navigation_torch{th}"]["env_steps_per_s"]
            res[f"ratio_lidar12_vs_vmas_torch{th}"] = res["deform_lidar12_metrics_off"]["env_steps_per_s"] / res[f"vmas_navigation_torch{th}"]["env_steps_per_s"]
            for tag in ("kinematic", "kinematic_lidar12"):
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


# ---------------------------------------------------------------------------------- ppo
def ppo_section(copies: int, rounds: int, tiny: bool, baseline: str | None = None, epochs: int | None = None, batch: int | None = None,
                threads: int = 2, profile: bool = False, torch_threads: int = 1, as_trained: bool = False) -> dict:
    """PPO on both adapters (see the module docstring).  ``torch_threads``: torch's threads for
    every engine and the baseline; ``as_trained``: the vector engines' rollouts on one torch
    thread and their updates on ``torch_threads``, as ``deform train ppo`` runs them
    (:class:`deform_train.ppo.TorchThreads`)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from deform_train.ppo import PPOSettings, TorchThreads, build_ppo
    from deform_train.vec_env import PettingZooVecEnv, VectorVecEnv

    torch.set_num_threads(torch_threads)  # for every engine, and the baseline's child
    settings = PPOSettings(n_steps=16, batch_size=256, n_epochs=1) if tiny else PPOSettings()
    if epochs is not None or batch is not None:  # the update's own hyper-parameters, to show their effect
        settings = dataclasses.replace(settings, n_epochs=epochs or settings.n_epochs, batch_size=batch or settings.batch_size)
    kw = {"scenario": "random_corridor", "num_robots": 4}
    engines = {"copies (PettingZooVecEnv)": lambda: PettingZooVecEnv(kw, copies=copies, seed=0),
               "vector (VectorVecEnv)": lambda: VectorVecEnv(kw, copies=copies, seed=0, threads=threads),
               "vector, kinematic dynamics (VectorVecEnv)": lambda: VectorVecEnv(kw | {"dynamics": "kinematic"}, copies=copies, seed=0, threads=threads)}

    class _Clock(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.collect = 0.0

        def _on_rollout_start(self) -> None:
            self._t0 = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.collect += time.perf_counter() - self._t0

        def _on_step(self) -> bool:
            return True

    # torch's threads per phase, set at every rollout's start and end: numba's OpenMP layer and
    # torch share one OpenMP runtime, so a parallel numba call (the vector engine on 2 threads)
    # leaves torch's OpenMP count at numba's (MKL's own count is not touched)
    threads_of = {name: TorchThreads(1 if as_trained and name.startswith("vector") else torch_threads, torch_threads) for name in engines}
    models = {}
    for name, make in engines.items():
        model = build_ppo(make(), settings, seed=0)
        model.learn(model.n_steps * model.n_envs)  # warm-up: compilation, the first update
        models[name] = model
    base = None
    if baseline:
        base = BaselinePPO(baseline, copies, settings, kw, torch_threads)
    names = list(engines) + (["copies, baseline checkout"] if base else [])
    stats: dict[str, dict] = {k: {"collect_s": 0.0, "total_s": 0.0, "robot_steps": 0} for k in names}
    for _ in range(rounds):
        if base is not None:
            steps = settings.n_steps * copies * 4 * (1 if tiny else 2)
            c, t = base.learn(steps)
            s = stats["copies, baseline checkout"]
            s["collect_s"] += c
            s["total_s"] += t
            s["robot_steps"] += steps
        for name, model in models.items():
            clock = _Clock()
            steps = model.n_steps * model.n_envs * (1 if tiny else 2)
            t0 = time.perf_counter()
            model.learn(steps, callback=CallbackList([clock, threads_of[name]]), reset_num_timesteps=False)
            s = stats[name]
            s["total_s"] += time.perf_counter() - t0
            s["collect_s"] += clock.collect
            s["robot_steps"] += steps
    for s in stats.values():
        s["collect_robot_steps_per_s"] = s["robot_steps"] / s["collect_s"]
        s["train_robot_steps_per_s"] = s["robot_steps"] / s["total_s"]
        s["update_share"] = 1.0 - s["collect_s"] / s["total_s"]
    if base is not None:
        base.close()
    a, b = stats["copies (PettingZooVecEnv)"], stats["vector (VectorVecEnv)"]
    k = stats["vector, kinematic dynamics (VectorVecEnv)"]
    out = {
        "copies": copies, "robots": 4, "vector_threads": threads, "torch_threads": torch_threads, "torch_as_trained": as_trained,
        "settings": {k: getattr(settings, k) for k in ("n_steps", "batch_size", "n_epochs", "net_arch")},
        "results": stats, "rollout_ratio": b["collect_robot_steps_per_s"] / a["collect_robot_steps_per_s"],
        "train_ratio": b["train_robot_steps_per_s"] / a["train_robot_steps_per_s"],
        "kinematic_rollout_ratio": k["collect_robot_steps_per_s"] / a["collect_robot_steps_per_s"],
        "kinematic_train_ratio": k["train_robot_steps_per_s"] / a["train_robot_steps_per_s"],
    }
    if profile:
        out["update_profile"] = profile_update(models["vector (VectorVecEnv)"], threads_of["vector (VectorVecEnv)"])
    if base is not None:
        c = stats["copies, baseline checkout"]
        out["baseline"] = baseline
        out["baseline_modules"] = base.modules
        out["rollout_ratio_vs_baseline"] = b["collect_robot_steps_per_s"] / c["collect_robot_steps_per_s"]
        out["train_ratio_vs_baseline"] = b["train_robot_steps_per_s"] / c["train_robot_steps_per_s"]
        out["kinematic_rollout_ratio_vs_baseline"] = k["collect_robot_steps_per_s"] / c["collect_robot_steps_per_s"]
        out["kinematic_train_ratio_vs_baseline"] = k["train_robot_steps_per_s"] / c["train_robot_steps_per_s"]
    return out


# ---------------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="single env: steps per round at N <= 4 (fewer for larger N)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--sections", default="single,vector,ppo")
    ap.add_argument("--ppo-copies", type=int, default=32, help="ppo: env copies / worlds (x 4 robots = slots)")
    ap.add_argument("--vmas-threads", type=int, default=None, help="vector: torch threads of VMAS's second group (default: torch's own default); one thread is always measured")
    ap.add_argument("--ppo-baseline", default=None, metavar="PKGS",
                    help="ppo: also time PettingZooVecEnv of another checkout (a directory holding its deform_* packages) in a child process, interleaved")
    ap.add_argument("--ppo-threads", type=int, default=2, help="ppo: threads of the vector engine's compiled step (deform train ppo's default)")
    ap.add_argument("--single-baseline-commit", default=None, metavar="SHA",
                    help="single: also time this commit's env at each N on the defaults (a git worktree, in a child process), in the same rounds; "
                         "the JSON gets ours over it (ratios_vs_baseline)")
    ap.add_argument("--ppo-baseline-commit", default=None, metavar="SHA",
                    help=f"ppo: --ppo-baseline with this commit's packages, checked out as a git worktree (e.g. {FILING_COMMIT}, the code when the throughput issue was filed)")
    ap.add_argument("--ppo-torch-threads", type=int, default=1,
                    help="ppo: torch's threads for every engine and the baseline (default 1); 0: as deform train ppo runs, torch's own default "
                         "everywhere except the vector engines' rollouts, on one thread")
    ap.add_argument("--single-profile", action="store_true", help="single: also cProfile our env's steps at the largest N (the functions with the most time)")
    ap.add_argument("--ppo-profile", action="store_true", help="ppo: also cProfile one update of the vector engine's model (the functions with the most time)")
    ap.add_argument("--ppo-epochs", type=int, default=None, help="ppo: n_epochs of the update (default: PPOSettings')")
    ap.add_argument("--ppo-batch", type=int, default=None, help="ppo: batch_size of the update (default: PPOSettings')")
    ap.add_argument("--tiny", action="store_true", help="every section at a tiny size (a smoke test)")
    ap.add_argument("--load", type=int, default=0, help="busy processes running beside the measurement (0: quiet); the JSON records it")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", default=None, help="also write the figures, stamped with the code version and the machine, to this JSON file")
    args = ap.parse_args()
    from deform_lab.numba_cache import refresh

    if refresh():  # never time kernels built from older sources (see deform_lab.numba_cache)
        print("kernel cache: stale, removed (the first calls compile)", file=sys.stderr, flush=True)
    sections = {s.strip() for s in args.sections.split(",") if s.strip()}
    unknown = sections - {"single", "vector", "ppo"}
    if unknown:
        ap.error(f"unknown sections {sorted(unknown)}; choose from single, vector, ppo")
    if args.ppo_baseline and args.ppo_baseline_commit:
        ap.error("give --ppo-baseline or --ppo-baseline-commit, not both")
    if args.ppo_threads < 1:
        ap.error(f"--ppo-threads must be at least 1, got {args.ppo_threads}")
    if args.ppo_torch_threads < 0:
        ap.error(f"--ppo-torch-threads must be 0 (torch's default) or more, got {args.ppo_torch_threads}")
    ppo_only = [f for f, v in (("--ppo-baseline", args.ppo_baseline), ("--ppo-baseline-commit", args.ppo_baseline_commit), ("--ppo-profile", args.ppo_profile))
                if v]
    if ppo_only and "ppo" not in sections:
        ap.error(f"{', '.join(ppo_only)} need{'s' if len(ppo_only) == 1 else ''} the ppo section (--sections ...,ppo)")
    single_only = [f for f, v in (("--single-baseline-commit", args.single_baseline_commit), ("--single-profile", args.single_profile)) if v]
    if single_only and "single" not in sections:
        ap.error(f"{', '.join(single_only)} need{'s' if len(single_only) == 1 else ''} the single section (--sections single,...)")
    if args.load < 0:
        ap.error(f"--load must be >= 0, got {args.load}")
    steps = min(args.steps, 200) if args.tiny else args.steps
    out: dict = {"load_average": os.getloadavg(), "cpus": os.cpu_count(), "load": args.load}
    if "ppo" in sections:  # torch's own default, read before the vector section sets it
        import torch

        args.torch_default_threads = torch.get_num_threads()
    with busy(args.load):
        _measure(args, sections, steps, out)
    out["load_average_end"] = os.getloadavg()
    if args.out:
        from deform_env.provenance import provenance

        doc = {"provenance": provenance(1), "argv": sys.argv[1:], **out}
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump(doc, f, indent=1)
        os.replace(tmp, args.out)
    if args.json:
        print(json.dumps(out))
        return
    _print(out)


def _measure(args, sections: set, steps: int, out: dict) -> None:
    """The sections asked for, into ``out``."""
    if "single" in sections:
        tree = None
        if args.single_baseline_commit:
            pkgs, sha, tree = baseline_packages(args.single_baseline_commit, "--single-baseline-commit")
        try:
            s = single_section(steps, args.rounds, args.tiny, pkgs if tree else None, args.single_profile)
        finally:
            if tree:
                remove_baseline(tree)
        if tree:
            s["baseline_commit"] = sha
        out["single"] = s
        out["peer"] = s["peer"]  # the keys of earlier versions
        out["ratio_N4_vs_mpe2"] = s["ratios"]["N4"]
    if "vector" in sections:
        import torch

        out["vector"] = vector_section(args.rounds, args.tiny, args.vmas_threads or torch.get_num_threads())
    if "ppo" in sections:
        import numba

        tree = None
        if args.ppo_baseline_commit:
            args.ppo_baseline, sha, tree = baseline_packages(args.ppo_baseline_commit)
        try:
            out["ppo"] = ppo_section(4 if args.tiny else args.ppo_copies, 1 if args.tiny else args.rounds, args.tiny, args.ppo_baseline, args.ppo_epochs,
                                     args.ppo_batch, min(args.ppo_threads, numba.config.NUMBA_NUM_THREADS), args.ppo_profile,
                                     args.ppo_torch_threads or args.torch_default_threads, args.ppo_torch_threads == 0)
        finally:
            if tree:
                remove_baseline(tree)
        if args.ppo_baseline_commit:
            out["ppo"]["baseline_commit"] = sha


def _print(out: dict) -> None:
    if out.get("load"):
        print(f"load: {out['load']} busy process(es) beside the measurement")
    print(f"load average at start {tuple(round(x, 2) for x in out['load_average'])}, end {tuple(round(x, 2) for x in out['load_average_end'])} on {out['cpus']} cpus")
    if "single" in out:
        s = out["single"]
        print(f"\nsingle env ({s['peer']} peer)\n{'env':<30}{'steps/s median':>16}{'p95 step us':>13}{'robot-steps/s':>15}")
        for k, v in s["results"].items():
            print(f"{k:<30}{v['median']:>16,.0f}{v['p95_us']:>13,.0f}{v['robot_steps_per_s']:>15,.0f}")
        print("ratios deform / MPE2 at the same N: " + ", ".join(f"{k} {v:.2f}" for k, v in s["ratios"].items()))
        if "ratios_vs_baseline" in s:
            print(f"ratios deform / {s.get('baseline_commit', s['baseline'])[:12]} at the same N, median of chunk pairs: "
                  + ", ".join(f"{k} {v:.3f}" for k, v in s["ratios_vs_baseline"].items())
                  + "; of the medians: " + ", ".join(f"{k} {v:.3f}" for k, v in s["median_ratios_vs_baseline"].items()))
        if "profile" in s:
            u = s["profile"]
            print(f"{u['env']} under cProfile: {u['profiled_us_per_step']:,.0f} us per step over {u['steps']} steps; most time of their own (us per step):")
            for r in u["top_tottime"]:
                print(f"  {r['share']:>5.0%} {r['us_per_step']:>7.1f}  {r['calls'] / u['steps']:>5.1f}/step  {r['function']}")
    if "vector" in out:
        v = out["vector"]
        print(f"\nvector env vs VMAS navigation (torch threads {v['torch_threads']}; ours on as many: {v.get('deform_threads')})")
        print(f"{'B':>6} {'group':<8}{'what':<38}{'env-steps/s':>14}{'robot-steps/s':>15}{'p95 us/world-step':>19}")
        for b, groups in v["results"].items():
            for g, res in groups.items():
                for k, x in res.items():
                    if not k.startswith("ratio"):
                        print(f"{b[1:]:>6} {g:<8}{k:<38}{x['env_steps_per_s']:>14,.0f}{x['robot_steps_per_s']:>15,.0f}{x['p95_us_per_world_step']:>19,.1f}")
                for k, ratio in res.items():
                    if k.startswith("ratio"):
                        what = "default" if k.startswith("ratio_vs_") else k.removeprefix("ratio_").split("_vs_")[0]
                        print(f"{'':>6} {g:<8}ratio deform ({what}, metrics off) / VMAS: {ratio:.2f}")
        if "trig_floor" in v:
            f = v["trig_floor"]
            print(f"exact cos + sin of one world's {f['rays_per_world']} ray angles: {f['us_per_world_step']:.1f} us "
                  f"(at most {f['env_steps_per_s_one_thread_at_most']:,.0f} env-steps/s per thread were that the whole step)")
    if "ppo" in out:
        p = out["ppo"]
        print(f"\nPPO, {p['copies']} copies x {p['robots']} robots, settings {p['settings']}, vector engine on {p.get('vector_threads', 1)} threads, torch on {p.get('torch_threads', 1)}")
        for k, x in p["results"].items():
            print(f"{k:<42} rollout {x['collect_robot_steps_per_s']:>9,.0f} robot-steps/s   end-to-end {x['train_robot_steps_per_s']:>9,.0f}   update share {x['update_share']:.0%}")
        print(f"ratios vector / copies: rollout {p['rollout_ratio']:.2f}, end-to-end {p['train_ratio']:.2f}")
        if "update_profile" in p:
            u = p["update_profile"]
            print(f"one update: {u['update_s']:.2f} s, {u['gradient_steps']} gradient steps on {u['samples']} samples; most time of their own:")
            for r in u["top_tottime"]:
                print(f"  {r['share']:>5.0%}  {r['calls']:>7}  {r['function']}")
        if "baseline" in p:
            print(f"ratios vector / copies of {p['baseline']}: rollout {p['rollout_ratio_vs_baseline']:.2f}, end-to-end {p['train_ratio_vs_baseline']:.2f}")
            print(f"ratios vector (kinematic dynamics) / copies of {p['baseline']}: rollout {p['kinematic_rollout_ratio_vs_baseline']:.2f}, "
                  f"end-to-end {p['kinematic_train_ratio_vs_baseline']:.2f}")


if __name__ == "__main__":
    sys.exit(main())
