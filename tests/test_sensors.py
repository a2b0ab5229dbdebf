"""Ray ranges against the analytic geometry."""

import numpy as np
import pytest

from deform_env.geometry import ObstacleSet, cast_rays
from deform_env.scenarios import Box, Cylinder, Wall
from deform_env.sensors import DepthCamera, DepthCameraConfig, Lidar, LidarConfig

BIG = np.array([[-50.0, -50.0], [50.0, 50.0]])


def test_lidar_range_to_a_wall():
    world = ObstacleSet.from_obstacles([Wall((2.0, -5.0), (2.0, 5.0), 0.2)], BIG)
    lidar = Lidar(LidarConfig(num_rays=72, range_max=3.5))
    r = lidar.scan(world, np.array([[0.0, 0.0]]), np.array([0.0]), 0.105)[0]
    assert r[0] == pytest.approx(1.9, abs=1e-9)  # straight ahead: inner face at x = 1.9
    k = 6  # 30 degrees to the left
    assert r[k] == pytest.approx(1.9 / np.cos(np.radians(30)), abs=1e-9)
    assert r[36] == pytest.approx(3.5)  # behind: no return reads range_max


def test_ray_to_a_cylinder_and_a_rotated_box():
    world = ObstacleSet.from_obstacles([Cylinder((3.0, 0.5), 0.5), Box((0.0, -3.0), (2.0, 1.0), 90.0)], BIG)
    ang = np.array([[np.arctan2(0.5, 3.0), -np.pi / 2]])
    hit, _ = cast_rays(world, np.zeros((1, 2)), ang, 10.0)
    assert hit[0, 0] == pytest.approx(np.hypot(3.0, 0.5) - 0.5, abs=1e-9)
    # the box is rotated 90 deg: its 2 m side runs along y, so its top face is at y = -2
    assert hit[0, 1] == pytest.approx(2.0, abs=1e-9)


def test_ray_grazing_the_wall_end_cap():
    world = ObstacleSet.from_obstacles([Wall((2.0, 0.0), (2.0, 5.0), 0.2)], BIG)
    # a ray along y = -0.05 hits the round cap of radius 0.1 around (2, 0)
    hit, _ = cast_rays(world, np.array([[0.0, -0.05]]), np.array([[0.0]]), 10.0)
    assert hit[0, 0] == pytest.approx(2.0 - np.sqrt(0.1**2 - 0.05**2), abs=1e-9)


def test_lidar_sees_teammates_and_depth_erases_them():
    world = ObstacleSet.from_obstacles([Wall((3.0, -5.0), (3.0, 5.0), 0.2)], BIG)
    pos = np.array([[0.0, 0.0], [1.0, 0.0]])
    head = np.zeros(2)
    lid = Lidar().scan(world, pos, head, 0.105)
    assert lid[0, 0] == pytest.approx(1.0 - 0.105, abs=1e-9)
    dep = DepthCamera(DepthCameraConfig(num_rays=65)).scan(world, pos, head, 0.105)
    assert dep[0, 32] == pytest.approx(4.5)  # no return where the teammate is
    dep_t = DepthCamera(DepthCameraConfig(num_rays=65, teammates="transparent")).scan(world, pos, head, 0.105)
    assert dep_t[0, 32] == pytest.approx(2.9, abs=1e-9)  # the wall behind the teammate
    assert dep[1, 32] == pytest.approx(1.9, abs=1e-9)


def test_near_readings_saturate_at_range_min():
    world = ObstacleSet.from_obstacles([Wall((0.15, -1.0), (0.15, 1.0), 0.1)], BIG)
    r = Lidar().scan(world, np.zeros((1, 2)), np.zeros(1), 0.105)
    assert r[0, 0] == pytest.approx(0.12)


def test_depth_fov_geometry():
    cam = DepthCamera()
    assert len(cam.offsets) == 64
    assert np.degrees(cam.offsets[-1] - cam.offsets[0]) == pytest.approx(85.2)
    with pytest.raises(ValueError, match="teammates"):
        DepthCameraConfig(teammates="ghost")
