"""Multi-agent PPO on RLlib (Ray's new API stack), one policy shared by every robot:
``deform train rllib --scenario S --iterations K --out DIR``, and the loader ``rllib:DIR``.

The env is the PettingZoo parallel env itself, wrapped by RLlib's ``ParallelPettingZooEnv``;
every robot maps to the one module ``"shared"`` (parameter sharing).  The learner sees the raw
observation vector (SI units, the same for every policy); RLlib's default MLP module.

RLlib pins an exact Gymnasium (ray 2.61: gymnasium 1.2.2), older than the one this project pins,
so RLlib lives in a separate environment: ``make rllib-venv`` (see the README, "RLlib").  Nothing
else in the package imports this module.

Outputs: ``DIR/`` (RLlib's checkpoint of the algorithm), ``DIR/curve.csv`` (one row per
iteration: iteration, env steps, episodes, mean episode return, wall seconds) and ``DIR.json``
(how it was made).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from deform_env.policy import Policy
from deform_env.spec import TeamSpec

__all__ = ["train_rllib", "RLlibPolicy", "MODULE_ID"]

#: the one module every robot maps to
MODULE_ID = "shared"


def _env_creator(config: dict) -> Any:
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import deform_env

    return ParallelPettingZooEnv(deform_env.parallel_env(scenario=config.get("scenario", "corridor"), num_robots=int(config.get("num_robots", 4)),
                                                         max_cycles=config.get("max_cycles")))


def train_rllib(
    scenario: str = "corridor",
    iterations: int = 10,
    seed: int = 0,
    out: str | Path = "models/rllib_corridor",
    num_robots: int = 4,
    max_cycles: int | None = None,
    batch: int = 4000,
    minibatch: int = 500,
    epochs: int = 5,
    env_runners: int = 0,
    num_cpus: int | None = None,
    log=print,
) -> Path:
    """Train ``iterations`` PPO iterations of ``batch`` env steps each; returns the checkpoint directory.

    Args:
        env_runners: RLlib env-runner actors (0: sample in the driver).
        num_cpus: CPUs of the local Ray (None: all cores).
    """
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    from .seeds import check_training_seeds

    check_training_seeds([seed], "RLlib")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not ray.is_initialized():
        ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
    register_env("deform_formation", _env_creator)
    config = (
        PPOConfig()
        .environment("deform_formation", env_config={"scenario": scenario, "num_robots": num_robots, "max_cycles": max_cycles})
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=lambda agent_id, *args, **kwargs: MODULE_ID)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={MODULE_ID: RLModuleSpec()}))
        .env_runners(num_env_runners=env_runners)
        .training(train_batch_size_per_learner=batch, minibatch_size=min(minibatch, batch), num_epochs=epochs)
        .debugging(seed=seed)
    )
    algo = config.build_algo()
    t0 = time.perf_counter()
    rows = []
    for it in range(1, iterations + 1):
        res = algo.train()
        runners = res.get("env_runners", {})
        rows.append({
            "iteration": it,
            "env_steps": int(res.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled_lifetime", 0)) or 0),
            "episodes": int(runners.get("num_episodes_lifetime", runners.get("num_episodes", 0)) or 0),
            "return_mean": float(runners.get("episode_return_mean", float("nan"))),
            "wall_s": round(time.perf_counter() - t0, 2),
        })
        log(f"rllib iteration {it}: {rows[-1]['env_steps']} env steps, mean return {rows[-1]['return_mean']:.3f}, {rows[-1]['wall_s']:.0f} s")
    algo.save_to_path(str(out.resolve()))
    algo.stop()
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["iteration"])
        w.writeheader()
        w.writerows(rows)
    side = {"algo": "RLlib PPO (new API stack, one shared module)", "scenario": scenario, "num_robots": num_robots, "seed": seed, "iterations": iterations,
            "batch": batch, "minibatch": minibatch, "epochs": epochs, "wall_s": round(time.perf_counter() - t0, 1), "command": " ".join(sys.argv),
            "ray": ray.__version__}
    out.with_suffix(".json").write_text(json.dumps(side, indent=1))
    return out


class RLlibPolicy(Policy):
    """The shared module of an RLlib checkpoint (:func:`train_rllib`) as a team policy: the mean
    of its Gaussian for each robot's observation (deterministic).  Registry: ``rllib:DIR``."""

    def __init__(self, path: str | Path) -> None:
        from ray.rllib.core.rl_module.rl_module import RLModule

        ckpt = Path(path)
        module_dir = ckpt / "learner_group" / "learner" / "rl_module" / MODULE_ID
        if not module_dir.is_dir():
            raise ValueError(f"rllib:{path}: no RLlib checkpoint with a {MODULE_ID!r} module there (expected {module_dir})")
        self.module = RLModule.from_checkpoint(module_dir)
        self.path = ckpt

    def __repr__(self) -> str:
        return f"RLlibPolicy({str(self.path)!r})"

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.spec = spec

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        import torch

        agents = [a for a in self.spec.agents if a in observations]
        x = torch.as_tensor(np.stack([observations[a] for a in agents]), dtype=torch.float32)
        with torch.no_grad():
            dist = self.module.forward_inference({"obs": x})["action_dist_inputs"].numpy()
        mean = np.clip(dist[:, : dist.shape[1] // 2], -1.0, 1.0).astype(np.float32)
        return {a: mean[i] for i, a in enumerate(agents)}
