"""The **ppo** section of ``benchmarks/env_throughput.py``: SB3 PPO on ``PettingZooVecEnv`` and on
``VectorVecEnv`` with the same network and settings, rollout and end to end (see that script's
docstring)."""

from __future__ import annotations

import dataclasses
import time

from ppo_baseline import BaselinePPO
from profiles import profile_update

__all__ = ["ppo_section"]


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
