"""cProfile figures of ``benchmarks/env_throughput.py``: one PPO update (``--ppo-profile``) and
the single env's steps at its largest N (``--single-profile``), each as the functions with the
most time of their own.

A compiled kernel is one Python call, so its row holds its whole compiled time (a numba
dispatcher's, e.g. ``kernels.py:(sense)``); pymunk's C step is inside the drive kernel
(``chipmunk.py:(drive)``).  cProfile adds a fixed cost to every Python call, so a profiled step
is longer than a timed one: the step profile records both, and its shares lean towards the
functions that make many small calls.
"""

from __future__ import annotations

import cProfile
import os
import pstats
import time
from collections.abc import Callable

__all__ = ["profile_steps", "profile_update", "top_tottime"]


def top_tottime(prof: cProfile.Profile, top: int, per: int | None = None) -> list[dict]:
    """The ``top`` functions with the most time of their own: ``function`` (file:line(name)),
    ``calls``, ``share`` of the profiled total and, given ``per`` (steps), ``us_per_step``."""
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values()) or 1.0
    rows = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:top]
    out = []
    for (f, line, name), v in rows:
        r = {"function": f"{os.path.basename(f)}:{line}({name})", "calls": v[1], "share": v[2] / total}
        if per:
            r["us_per_step"] = v[2] / per * 1e6
        out.append(r)
    return out


def profile_steps(run: Callable[[int], float], steps: int, top: int = 14) -> dict:
    """cProfile of ``run(steps)`` (a :func:`pz_runner.pz_runner` timing loop, warmed up):
    ``steps``, the profiled step (``profiled_us_per_step``, us) and :func:`top_tottime`."""
    prof = cProfile.Profile()
    prof.enable()
    wall = run(steps)
    prof.disable()
    return {"steps": steps, "profiled_us_per_step": wall / steps * 1e6, "top_tottime": top_tottime(prof, top, steps)}


def profile_update(model, threads, top: int = 12) -> dict:
    """cProfile of one PPO update (SB3's ``train()`` after one rollout): its time, gradient steps,
    and the functions with the most time of their own, each as a share of the update.
    ``threads``: the run's :class:`deform_train.ppo.TorchThreads`."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    prof = cProfile.Profile()
    t = {}

    class _Start(BaseCallback):
        def _on_rollout_end(self) -> None:
            t["t0"] = time.perf_counter()
            prof.enable()

        def _on_step(self) -> bool:
            return True

    model.learn(model.n_steps * model.n_envs, callback=CallbackList([threads, _Start()]), reset_num_timesteps=False)
    prof.disable()
    wall = time.perf_counter() - t["t0"]
    return {
        "update_s": wall, "samples": model.n_steps * model.n_envs, "gradient_steps": model.n_epochs * -(-model.n_steps * model.n_envs // model.batch_size),
        "top_tottime": top_tottime(prof, top),
    }
