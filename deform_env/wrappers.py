"""Gymnasium single-agent views of the team env.

:class:`JointControlEnv` (``gym.make("deform_env/Corridor-v0")``): one agent controls the whole
team.  :class:`SingleLearnerEnv` (``gym.make("deform_env/CorridorSingle-v0")``): one robot
learns, its teammates are driven by the DEFORM expert (tables below).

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

__all__ = ["JointControlEnv", "SingleLearnerEnv"]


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
        if seed is None and self.team._np_random is None:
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


class SingleLearnerEnv(gym.Env):
    """One robot learns while the DEFORM expert drives its teammates.

    ===============  ======================================================================
    Observation      the learner's observation vector, the env's ``Box(float32, (size,))``
                     (``features=True``: :func:`train.features.ego_features`, ``(F,)``)
    Action           ``Box(-1, 1, (2,), float32)``: the learner's normalised (speed, turn)
    Reward           the learner's reward from the team env
    Termination      the team reached the goal (or a collision ended it); truncation at
                     ``max_cycles``
    Info             ``{"expert_action": what the expert would have done for the learner,
                     "agents": per-robot infos}`` and ``episode`` metrics on the last step
    ===============  ======================================================================

    The expert plans for the whole team from the observations, as it does when it drives all
    robots; the learner's action replaces the expert's for its own robot.  Rewarding the
    learner for what the team does is what makes this a test of fitting into an expert team.

    Args:
        scenario: as for :class:`FormationParallelEnv`.
        learner: the learning robot's agent name.
        teammates: registry key of the teammates' policy (default the expert, ``deform``).
        features: give the learner ego-centric features instead of the raw observation.
        render_mode, **kwargs: as for :class:`FormationParallelEnv`.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Any = "corridor", learner: str = "robot_0", teammates: str = "deform", features: bool = False,
                 render_mode: str | None = None, **kwargs: Any) -> None:
        self.team = FormationParallelEnv(scenario=scenario, render_mode=render_mode, **kwargs)
        if learner not in self.team.possible_agents:
            raise ValueError(f"learner {learner!r} is not an agent of this team; agents: {', '.join(self.team.possible_agents)}")
        from policies import make_policy

        self.learner = learner
        self.expert = make_policy(teammates)
        self.features = features
        self.render_mode = render_mode
        if features:
            from train.features import feature_size

            self.team.reset(seed=0)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (feature_size(self.team.team_spec),), np.float32)
        else:
            self.observation_space = self.team.observation_space(learner)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._obs: dict | None = None

    def _view(self, obs: dict) -> np.ndarray:
        o = obs[self.learner]
        if self.features:
            from train.features import ego_features

            spec = self.team.team_spec
            return ego_features(spec, o[None], [spec.agents.index(self.learner)])[0]
        return np.asarray(o, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is None and self.team._np_random is None:
            seed = int(self.np_random.integers(2**31))
        obs, infos = self.team.reset(seed=seed, options=options)
        self.expert.reset(self.team.team_spec, seed=seed)
        self._obs = obs
        return self._view(obs), {"agents": infos}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self._obs is None:
            raise RuntimeError("step() before reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action for {self.learner} must have shape (2,), got {a.shape}")
        acts = self.expert.act(self._obs)
        expert_action = np.asarray(acts[self.learner], np.float32)
        acts = dict(acts)
        acts[self.learner] = a
        target = self.expert.intended_formation() if callable(getattr(self.expert, "intended_formation", None)) else None
        self.team.set_intended_formation(None if not target else target["positions"])
        obs, rew, term, trunc, infos = self.team.step(acts)
        self._obs = obs
        info: dict = {"expert_action": expert_action, "agents": infos}
        if "episode" in infos[self.learner]:
            info["episode"] = infos[self.learner]["episode"]
        if self.learner not in obs:  # not expected (the env returns final observations), but never crash
            obs = {self.learner: np.zeros(self.team.observation_space(self.learner).shape, np.float32)}
        return self._view(obs), float(rew[self.learner]), bool(term[self.learner]), bool(trunc[self.learner]), info

    def render(self) -> np.ndarray | None:
        return self.team.render()

    def close(self) -> None:
        self.team.close()
