"""Reward terms and their weights.

The reward of a step is the sum of five terms (``infos[agent]["reward_terms"]`` gives each):

===============  ===========================================================================
term             value
===============  ===========================================================================
``progress``     ``w_progress`` x metres the team advanced along the guidance path (mean over
                 robots of each robot's arc-length gain); per-robot mode: the robot's own gain
``formation``    ``-w_formation`` x the team's label-free shape error (m, RMS) against the
                 closest formation of the library, oriented along the team's mean heading
``collision``    ``-w_collision`` x new collision events (robot-obstacle and robot-robot) of
                 the whole team; per-robot mode: the robot's own events
``goal``         ``+w_goal`` once, on the step the team reaches the goal
``time``         ``-w_time`` every step
===============  ===========================================================================

Team-shared by default (every robot gets the same reward); ``RewardConfig(per_robot=True)``
gives each robot its own progress and collision terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RewardConfig", "TERMS", "compute_rewards"]

TERMS = ("progress", "formation", "collision", "goal", "time")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms (see module docstring)."""

    w_progress: float = 1.0
    w_formation: float = 0.05
    w_collision: float = 1.0
    w_goal: float = 10.0
    w_time: float = 0.01
    per_robot: bool = False

    def weights(self) -> np.ndarray:
        """``(5,)`` the weights in the order of :data:`TERMS` (the compiled kernel's input)."""
        return np.array([self.w_progress, self.w_formation, self.w_collision, self.w_goal, self.w_time], np.float64)


def compute_rewards(
    config: RewardConfig,
    progress: np.ndarray,
    formation_error: float,
    events: np.ndarray,
    reached_goal: bool,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Per-robot rewards of one step.

    Args:
        config: weights.
        progress: ``(N,)`` arc-length gain of each robot along the guidance path, m.
        formation_error: team shape error, m.
        events: ``(N,)`` new collision events per robot.
        reached_goal: the team reached the goal on this step.

    Returns:
        ``(rewards (N,), {term: (N,) values})``.
    """
    n = len(progress)
    if config.per_robot:
        prog = config.w_progress * np.asarray(progress, float)
        coll = -config.w_collision * np.asarray(events, float)
    else:
        prog = np.full(n, config.w_progress * float(np.mean(progress)))
        coll = np.full(n, -config.w_collision * float(np.sum(events)))
    form = -config.w_formation * float(formation_error)
    goal = config.w_goal if reached_goal else 0.0
    time = -config.w_time
    terms = {
        "progress": prog,
        "formation": np.full(n, form),
        "collision": coll,
        "goal": np.full(n, goal),
        "time": np.full(n, time),
    }
    return prog + form + coll + goal + time, terms
