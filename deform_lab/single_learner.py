"""One robot learns while a team policy (the DEFORM expert by default) drives its teammates.

``gym.make("deform_env/CorridorSingle-v0")`` (every scenario has its ``...Single-v0`` id).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from deform_env.env import FormationParallelEnv
from deform_env.registry import make_policy
from deform_policies.features import ego_features, feature_size

__all__ = ["SingleLearnerEnv"]


class SingleLearnerEnv(gym.Env):
    """One robot learns while the DEFORM expert drives its teammates.

    ===============  ======================================================================
    Observation      the learner's observation vector, the env's ``Box(float32, (size,))``
                     (``features=True``: :func:`deform_policies.features.ego_features`, ``(F,)``)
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
        self.learner = learner
        self.expert = make_policy(teammates)
        self.features = features
        self.render_mode = render_mode
        if features:
            self.team.reset(seed=0)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (feature_size(self.team.team_spec),), np.float32)
        else:
            self.observation_space = self.team.observation_space(learner)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._obs: dict | None = None

    def _view(self, obs: dict) -> np.ndarray:
        o = obs[self.learner]
        if self.features:
            spec = self.team.team_spec
            return ego_features(spec, o[None], [spec.agents.index(self.learner)])[0]
        return np.asarray(o, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is None and not self.team.is_seeded:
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
        target = self.expert.intended_formation() if callable(getattr(self.expert, "intended_formation", None)) else None  # duck-typed teammates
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
