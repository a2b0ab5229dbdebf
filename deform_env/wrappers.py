"""The Gymnasium single-agent view of the team env: one agent controls the whole team.

:class:`JointControlEnv` is ``gym.make("deform_env/Corridor-v0")`` (and every other scenario's
id).  The other single-agent view, one robot learning among expert teammates
(``gym.make("deform_env/CorridorSingle-v0")``), needs a controller and lives in
:mod:`deform_lab.single_learner`.

===============  ==========================================================================
Observation      the N robots' observation vectors concatenated in agent order,
                 ``Box(float32, (N * size,))``
Action           ``Box(-1, 1, (2N,), float32)``: ``[a_0, w_0, a_1, w_1, ...]``, robot i's
                 normalised (speed, turn rate) pair at ``2i : 2i + 2``
Reward           the mean of the robots' rewards (equal to each robot's when team-shared)
Termination      the team reached the goal; truncation at ``max_cycles``
Info             ``{"agents": per-robot infos, "episode": metrics}`` (metrics on the last step)
===============  ==========================================================================
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .env import FormationParallelEnv

__all__ = ["JointControlEnv"]


class JointControlEnv(gym.Env):
    """Joint control of the whole team as one Gymnasium env.

    Args:
        scenario: as for :class:`FormationParallelEnv`.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        **kwargs: any other :class:`FormationParallelEnv` argument.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Any = "corridor", render_mode: str | None = None, **kwargs: Any) -> None:
        self.team = FormationParallelEnv(scenario=scenario, render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        n = self.team.num_robots
        sp = self.team.observation_space(self.team.possible_agents[0])
        self.observation_space = gym.spaces.Box(np.tile(sp.low, n), np.tile(sp.high, n), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2 * n,), np.float32)

    def _join(self, obs: dict) -> np.ndarray:
        return np.concatenate([obs[a] for a in self.team.possible_agents]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is None and not self.team.is_seeded:
            seed = int(self.np_random.integers(2**31))
        obs, infos = self.team.reset(seed=seed, options=options)
        return self._join(obs), {"agents": infos}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.asarray(action, dtype=np.float64)
        n = self.team.num_robots
        if a.shape != (2 * n,):
            raise ValueError(f"joint action must have shape ({2 * n},) for {n} robots, got {a.shape}")
        acts = {ag: a[2 * i : 2 * i + 2] for i, ag in enumerate(self.team.possible_agents)}
        obs, rew, term, trunc, infos = self.team.step(acts)
        info: dict = {"agents": infos}
        first = infos[self.team.possible_agents[0]]
        if "episode" in first:
            info["episode"] = first["episode"]
        reward = float(np.mean(list(rew.values())))
        return self._join(obs), reward, bool(any(term.values())), bool(any(trunc.values())), info

    def render(self) -> np.ndarray | None:
        return self.team.render()

    def close(self) -> None:
        self.team.close()
