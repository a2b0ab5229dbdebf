"""Teams that stand still and report a known formation target (for the evaluation tests).

Every robot commands v = w = 0, so the team keeps its start positions ``P``; the policy's own
target is ``P`` moved by a known map, which fixes every formation error of the episode:

* :func:`shifted` — ``P`` translated: every error is 0;
* :func:`rotated` — ``P`` turned 40 degrees about a point and translated: the shape errors
  (E_sim, e_SE2, e_Sim) are 0, E_dist (not rotation-invariant) is not;
* :func:`distorted` — robot 0 moved 0.3 m sideways: E_dist is 2 x 0.3 = 0.6 m for any N.
"""

from __future__ import annotations

import numpy as np

ANGLE = np.radians(40.0)
SHIFT = np.array([1.5, -0.7])


def turn(p: np.ndarray, angle: float = ANGLE) -> np.ndarray:
    """``p`` turned by ``angle`` about the origin, then moved by :data:`SHIFT`."""
    c, s = np.cos(angle), np.sin(angle)
    return p @ np.array([[c, s], [-s, c]]) + SHIFT


def push(p: np.ndarray, d: float = 0.3) -> np.ndarray:
    """``p`` with robot 0 moved ``d`` m in +y."""
    q = p.copy()
    q[0, 1] += d
    return q


class StillTeam:
    """Stand still; report ``transform(observed positions)`` as the own target."""

    def __init__(self, transform) -> None:
        self.transform = transform

    def reset(self, spec, seed=None):
        self.spec, self.target = spec, None

    def act(self, observations):
        pose = self.spec.layout.slices["pose"]
        p = np.array([np.asarray(observations[a], float)[pose][:2] for a in self.spec.agents])
        self.target = self.transform(p)
        return {a: np.array([-1.0, 0.0], np.float32) for a in observations}

    def intended_formation(self):
        return None if self.target is None else {"name": "still", "positions": self.target}


def shifted() -> StillTeam:
    return StillTeam(lambda p: p + SHIFT)


def rotated() -> StillTeam:
    return StillTeam(turn)


def distorted() -> StillTeam:
    return StillTeam(push)
