"""The known global path and the look-ahead points."""

import numpy as np
import pytest

import deform_env
from deform_env.guidance import GuidancePath


@pytest.mark.parametrize("scenario", ["corridor", "obstacle_rich", "narrowing", "maze"])
def test_path_is_collision_free_and_joins_start_to_goal(scenario):
    env = deform_env.parallel_env(scenario=scenario)
    env.reset(seed=0)
    path = env.path
    assert np.allclose(path.points[-1], env.goal)
    assert np.linalg.norm(path.points[0] - env.world.positions.mean(0)) < 0.06  # the nominal start
    clear = env.obstacles.signed_distance(path.points[1:-1])
    assert clear.min() >= env.robot.radius  # inflated by the robot radius (+ margin on the grid)
    assert np.all(np.diff(path.s) <= 0.1 + 1e-9)  # resampled every 0.1 m


def test_lookahead_is_1_3_m_ahead_along_the_path():
    env = deform_env.parallel_env(scenario="corridor")
    env.reset(seed=0)
    s = env.path.project(env.world.positions, None, 0, 0)
    expected = env.path.point_at(s + 1.3)
    assert np.allclose(env.lookahead_points, expected)


def test_projection_window_keeps_progress_local():
    # a U-shaped path: the far leg is closer in space than the arc length suggests
    pts = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 1.0], [0.0, 1.0]])
    path = GuidancePath.from_points(pts)
    p = np.array([[0.5, 0.45]])
    assert path.project(p, np.array([0.5]), 1.0, 3.0)[0] == pytest.approx(0.5)  # stays on the first leg
    assert path.project(p, np.array([10.5]), 1.0, 3.0)[0] == pytest.approx(10.5)  # stays on the last leg
