"""Multi-agent PPO with one shared policy (stable-baselines3) — ``deform train ppo``.

Every robot of every env copy is one slot of the vector env, and one ``MlpPolicy`` acts for all
of them (parameter sharing).  The copies are the worlds of one
:class:`deform_train.vec_env.VectorVecEnv` (``engine="vector"``, the default: all worlds step
together in this process) or separate envs of :class:`deform_train.vec_env.PettingZooVecEnv`
(``engine="copies"``, optionally in subprocesses); both give the same slots, seeds and
experience, step for step.  ``train_ppo`` writes::

    OUT.zip                 the final model (SB3 format; ``deform eval --policy sb3:OUT.zip``)
    OUT.json                how it was made: scenario, robots, features, seed, timesteps, wall time
    OUT_curve.csv           the learning curve: timesteps, wall s, mean episode return, success
                            rate, mean episode length (over the episodes ended since the last row)
    OUT_checkpoints/        intermediate models every ``checkpoint_every`` timesteps
    TENSORBOARD_DIR/        optional TensorBoard logs

A "timestep" is one robot-step (SB3 counts slots), so 1e6 timesteps with 4 robots is 250 000
team steps.  PPO can start from a behaviour-cloned model (``init_from``): the same network.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.utils import set_random_seed

from deform_env.rewards import RewardConfig
from deform_policies.features import FEATURE_MAPS, FEATURES

from .vec_env import PettingZooVecEnv, VectorVecEnv

__all__ = ["PPOSettings", "build_ppo", "train_ppo", "CurveCallback", "TorchThreads", "FEATURES", "resolve_features"]


def resolve_features(features: str | None, init_from: str | None) -> str:
    """The feature map of a training run: ``features``, else the one ``init_from``'s sidecar
    names, else :data:`~deform_policies.features.FEATURES`.

    Raises:
        ValueError: a name no feature map has.
    """
    if features is None:
        side = Path(init_from).with_suffix(".json") if init_from else None
        features = json.loads(side.read_text()).get("features", FEATURES) if side is not None and side.exists() else FEATURES
    if features not in FEATURE_MAPS:
        raise ValueError(f"unknown feature map {features!r}; known: {', '.join(FEATURE_MAPS)}")
    return features



@dataclass(frozen=True)
class PPOSettings:
    """PPO hyper-parameters (SB3 names).  ``n_steps`` is per slot, so one rollout is
    ``n_steps x copies x N`` robot-steps."""

    n_steps: int = 256
    batch_size: int = 1024
    n_epochs: int = 5
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: tuple[int, ...] = (128, 128)
    log_std_init: float = -0.5

    def policy_kwargs(self) -> dict[str, Any]:
        return {"net_arch": {"pi": list(self.net_arch), "vf": list(self.net_arch)}, "log_std_init": self.log_std_init}


def build_ppo(venv: PettingZooVecEnv | VectorVecEnv, settings: PPOSettings = PPOSettings(), seed: int = 0, tensorboard_log: str | None = None, verbose: int = 0) -> PPO:
    """A fresh PPO model on ``venv`` (CPU)."""
    s = settings
    return PPO(
        "MlpPolicy", venv, n_steps=s.n_steps, batch_size=s.batch_size, n_epochs=s.n_epochs, learning_rate=s.learning_rate,
        gamma=s.gamma, gae_lambda=s.gae_lambda, clip_range=s.clip_range, ent_coef=s.ent_coef, vf_coef=s.vf_coef,
        max_grad_norm=s.max_grad_norm, policy_kwargs=s.policy_kwargs(), seed=seed, device="cpu",
        tensorboard_log=tensorboard_log, verbose=verbose,
    )


class TorchThreads(BaseCallback):
    """torch's intra-op threads by PPO phase: ``rollout`` while the envs step, ``update`` during
    SB3's gradient steps.

    With the vector engine on several threads its compiled kernels take the cores during a
    rollout, and torch's OpenMP threads, idle between the policy's small forward passes, may
    spin beside them (numba's OpenMP layer and torch share one OpenMP runtime); during the
    update the envs are idle and torch can have the cores.  ``deform train ppo`` runs the vector
    engine's rollouts with ``rollout=1`` and its updates on torch's default count.

    Args:
        rollout: torch threads while collecting a rollout (>= 1).
        update: torch threads for the update (>= 1).
    """

    def __init__(self, rollout: int, update: int) -> None:
        super().__init__()
        for name, v in (("rollout", rollout), ("update", update)):
            if not isinstance(v, (int, np.integer)) or int(v) < 1:
                raise ValueError(f"TorchThreads: {name} threads must be a whole number of at least 1, got {v!r}")
        self.rollout, self.update = int(rollout), int(update)

    def _on_rollout_start(self) -> None:
        torch.set_num_threads(self.rollout)

    def _on_rollout_end(self) -> None:
        torch.set_num_threads(self.update)

    def _on_step(self) -> bool:
        return True


class CurveCallback(BaseCallback):
    """Writes one learning-curve row per rollout (see the module docstring)."""

    def __init__(self, path: Path, num_robots: int) -> None:
        super().__init__()
        self.path = path
        self.num_robots = num_robots
        self.t0 = time.perf_counter()
        self._eps: list[dict] = []
        self.rows: list[dict] = []

    def _on_step(self) -> bool:
        for k, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"])):
            if done and k % self.num_robots == 0 and "episode" in info:
                self._eps.append(info["episode"])
        return True

    def _on_rollout_end(self) -> None:
        eps, self._eps = self._eps, []
        row = {
            "timesteps": int(self.num_timesteps),
            "wall_s": round(time.perf_counter() - self.t0, 1),
            "episodes": len(eps),
            "return_mean": float(np.mean([e["r"] for e in eps])) if eps else float("nan"),
            "success_rate": float(np.mean([bool(e.get("success", False)) for e in eps])) if eps else float("nan"),
            "length_mean": float(np.mean([e["l"] for e in eps])) if eps else float("nan"),
        }
        self.rows.append(row)
        new = not self.path.exists()
        with self.path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)


def write_sidecar(out: Path, info: dict[str, Any]) -> Path:
    """``OUT.json`` next to ``OUT.zip``."""
    path = out.with_suffix(".json")
    path.write_text(json.dumps(info, indent=1, default=str))
    return path


def train_ppo(
    scenario: str = "random_corridor",
    timesteps: int = 1_000_000,
    seed: int = 0,
    out: str | Path = "models/ppo_corridor",
    copies: int = 4,
    num_robots: int = 4,
    subprocess: bool = False,
    tensorboard: str | None = None,
    init_from: str | None = None,
    checkpoint_every: int = 100_000,
    progress_bar: bool = True,
    settings: PPOSettings = PPOSettings(),
    max_cycles: int | None = None,
    rewards: RewardConfig | None = None,
    engine: str = "vector",
    features: str | None = None,
    threads: int = 2,
    dynamics: str = "pymunk",
    ray_directions: str = "exact",
) -> Path:
    """Train PPO with a shared policy; returns the path of the final model (``OUT.zip``).

    ``rewards``: the env's reward weights (default :class:`deform_env.rewards.RewardConfig()`,
    team-shared); e.g. ``RewardConfig(per_robot=True, w_collision=5.0)`` gives each robot its
    own progress and a heavier collision term.  The env copies start from seeds ``seed ..
    seed + copies - 1`` (later episodes draw their worlds from the copies' generators), none of
    which may be an evaluation seed (:mod:`deform_train.seeds`).  ``engine``: ``"vector"``
    (:class:`VectorVecEnv`) or ``"copies"`` (:class:`PettingZooVecEnv`, which ``subprocess``
    needs).  ``features``: the feature map (default: ``init_from``'s, as its sidecar names it,
    else :data:`~deform_policies.features.FEATURES`).  ``threads``: threads of the vector
    engine's compiled step (at most numba's ``NUMBA_NUM_THREADS``, so 1 on a one-core machine);
    the results are the same on any number.  torch runs the rollouts of the vector engine on one
    thread and the updates on its default count (:class:`TorchThreads`; the sidecar records
    both).  ``dynamics``: the worlds' physics (the env's
    ``dynamics``: ``"pymunk"``, or ``"kinematic"``, the same robot model in one compiled call,
    pymunk's poses bit for bit until the first contact and close to them after it).
    ``ray_directions``: the env's (``"exact"``, or ``"rotated"``: ranges within rounding of the
    exact ones, without trigonometry per ray; :data:`deform_env.sensors.RAY_DIRECTIONS`).
    """
    if engine not in ("vector", "copies"):
        raise ValueError(f"engine must be 'vector' or 'copies', got {engine!r}")
    if subprocess and engine == "vector":
        raise ValueError("subprocess=True runs copies in child processes: it needs engine='copies'")
    from .seeds import check_training_seeds

    check_training_seeds(range(seed, seed + copies), "PPO")
    out = Path(out)
    if out.suffix == ".zip":
        out = out.with_suffix("")
    out.parent.mkdir(parents=True, exist_ok=True)
    set_random_seed(seed)
    kw: dict[str, Any] = {"scenario": scenario, "num_robots": num_robots}
    if max_cycles is not None:
        kw["max_cycles"] = max_cycles
    if rewards is not None:
        kw["rewards"] = rewards
    if dynamics != "pymunk":
        kw["dynamics"] = dynamics
    if ray_directions != "exact":  # the env checks the value (and names a bad one) when the engine builds it
        kw["ray_directions"] = ray_directions
    features = resolve_features(features, init_from)
    if not isinstance(threads, (int, np.integer)) or int(threads) < 1:
        raise ValueError(f"threads must be a whole number of at least 1, got {threads!r}")
    threads = min(int(threads), numba.config.NUMBA_NUM_THREADS)
    venv = (VectorVecEnv(kw, copies=copies, seed=seed, features=features, threads=threads) if engine == "vector"
            else PettingZooVecEnv(kw, copies=copies, seed=seed, subprocess=subprocess, features=features))
    if init_from:
        model = PPO.load(init_from, env=venv, device="cpu", tensorboard_log=tensorboard)
        model.set_random_seed(seed)
    else:
        model = build_ppo(venv, settings, seed, tensorboard)
    curve = out.parent / f"{out.name}_curve.csv"
    if curve.exists():
        curve.unlink()
    torch_threads = {"rollout": 1 if engine == "vector" else torch.get_num_threads(), "update": torch.get_num_threads()}
    cbs = [CurveCallback(curve, venv.num_robots), TorchThreads(**torch_threads)]
    if checkpoint_every:
        cbs.append(CheckpointCallback(max(1, checkpoint_every // venv.num_envs), str(out.parent / f"{out.name}_checkpoints"), name_prefix=out.name))
    t0 = time.perf_counter()
    model.learn(total_timesteps=int(timesteps), callback=CallbackList(cbs), progress_bar=progress_bar, tb_log_name=out.name)
    wall = time.perf_counter() - t0
    path = out.with_suffix(".zip")
    model.save(path)
    venv.close()
    write_sidecar(out, {
        "algo": "PPO", "features": features, "scenario": scenario, "num_robots": num_robots, "seed": seed,
        "timesteps": int(model.num_timesteps), "wall_s": round(wall, 1), "copies": copies, "engine": engine, "dynamics": dynamics, "ray_directions": ray_directions,
        "threads": threads if engine == "vector" else None, "torch_threads": torch_threads, "init_from": init_from,
        "settings": asdict(settings) if not init_from else None, "rewards": asdict(rewards) if rewards else None, "command": " ".join(sys.argv),
    })
    return path

