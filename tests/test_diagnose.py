"""The stall tracer: a team that does not move is a stall; a slot behind a wall is seen as blocked."""

from __future__ import annotations

import numpy as np

import deform_env
from deform_env.rollout import rollout
from deform_lab.diagnose import StallTrace, segment_blocked


class Parked(deform_env.Policy):
    """Stands still and reports slots 1 m ahead of each robot."""

    def reset(self, spec, seed=None):
        self.spec = spec
        self._target = None

    def act(self, observations):
        pos = np.stack([self.spec.layout.decode(observations[a])["pose"][:2] for a in self.spec.agents])
        self._target = {"name": "line", "positions": pos + [1.0, 0.0], "modes": ["formation"] * len(pos)}
        return {a: np.array([-1.0, 0.0], np.float32) for a in observations}

    def intended_formation(self):
        return self._target


def test_segment_blocked_sees_points_between_the_ends_only():
    wall = np.array([[0.5, y] for y in np.linspace(-1, 1, 21)])
    assert segment_blocked(np.array([0.0, 0.0]), np.array([1.0, 0.0]), wall, 0.1)
    assert not segment_blocked(np.array([0.0, 0.0]), np.array([0.0, 1.0]), wall, 0.1)
    assert not segment_blocked(np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.zeros((0, 2)), 0.1)


def test_a_parked_team_is_one_stall_with_every_robot_lagging():
    env = deform_env.parallel_env(scenario="corridor", max_cycles=150)
    pol = Parked()
    trace = StallTrace(pol, window_s=10.0)
    rollout(env, pol, seed=0, hooks=[trace])
    stalls = trace.stalls()
    assert len(stalls) == 1 and stalls[0].start == 0.1 and stalls[0].end == 15.0
    assert sorted(stalls[0].laggards) == [0, 1, 2, 3]
    assert all(f["moved"] < 0.01 and f["modes"] == {"formation": 1.0} for f in stalls[0].laggards.values())
    assert "robot 0" in stalls[0].describe()
