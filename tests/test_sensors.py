"""Ray ranges against the analytic geometry."""

import numba as nb
import numpy as np
import pytest

from deform_env import geometry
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


# The cast before the angular cull: every kept primitive against every ray.  The culled cast
# must give the same distances bit for bit.
@nb.njit(cache=False)
def _cast_every_pair(origins, angles, segs, discs, robots, self_index, max_range):  # pragma: no cover
    n_r, n_k = angles.shape
    obst = np.full((n_r, n_k), np.inf)
    mate = np.full((n_r, n_k), np.inf)
    seg_keep = np.empty(segs.shape[0], np.int64)
    rel = np.empty((segs.shape[0], 4))  # kept segments: start relative to the origin, direction
    disc_keep = np.empty(discs.shape[0], np.int64)
    mate_keep = np.empty(robots.shape[0], np.int64)
    for i in range(n_r):
        ox, oy = origins[i, 0], origins[i, 1]
        # cull primitives whose bounding box lies beyond the range
        ns = 0
        for k in range(segs.shape[0]):
            x0, y0, x1, y1 = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
            dx = max(min(x0, x1) - ox, 0.0, ox - max(x0, x1))
            dy = max(min(y0, y1) - oy, 0.0, oy - max(y0, y1))
            if dx * dx + dy * dy <= max_range * max_range:
                seg_keep[ns] = k
                rel[ns, 0], rel[ns, 1] = segs[k, 0] - ox, segs[k, 1] - oy
                rel[ns, 2], rel[ns, 3] = segs[k, 2] - segs[k, 0], segs[k, 3] - segs[k, 1]
                ns += 1
        nd = 0
        for k in range(discs.shape[0]):
            dx, dy = discs[k, 0] - ox, discs[k, 1] - oy
            rr = max_range + discs[k, 2]
            if dx * dx + dy * dy <= rr * rr:
                disc_keep[nd] = k
                nd += 1
        # teammates: those whose disc comes within the range (1 um of margin for rounding)
        nm = 0
        for m in range(robots.shape[0]):
            if m == self_index[i]:
                continue
            dx, dy = robots[m, 0] - ox, robots[m, 1] - oy
            rr = max_range + robots[m, 2] + 1e-6
            if dx * dx + dy * dy <= rr * rr:
                mate_keep[nm] = m
                nm += 1
        for j in range(n_k):
            dxr, dyr = np.cos(angles[i, j]), np.sin(angles[i, j])
            best = np.inf
            for q in range(ns):
                px, py, ex, ey = rel[q, 0], rel[q, 1], rel[q, 2], rel[q, 3]
                den = dxr * ey - dyr * ex
                if den != 0.0:
                    # t = nt / den and s = nu / den; a quotient has the sign of its numerator
                    # times the denominator's, so the hit can be ruled out before dividing
                    nt, nu = px * ey - py * ex, px * dyr - py * dxr
                    if (den > 0.0 and (nt < 0.0 or nu < 0.0)) or (den < 0.0 and (nt > 0.0 or nu > 0.0)):
                        continue
                    t = nt / den
                    s = nu / den
                    if t >= 0.0 and s >= 0.0 and s <= 1.0 and t < best:
                        best = t
            for q in range(nd):
                k = disc_keep[q]
                t = geometry._ray_disc(ox, oy, dxr, dyr, discs[k, 0], discs[k, 1], discs[k, 2])
                if t < best:
                    best = t
            obst[i, j] = best
            bm = np.inf
            for q in range(nm):
                m = mate_keep[q]
                t = geometry._ray_disc(ox, oy, dxr, dyr, robots[m, 0], robots[m, 1], robots[m, 2])
                if t < bm:
                    bm = t
            mate[i, j] = bm
    return obst, mate




def _random_scene(rng, n_robots, n_rays):
    segs = rng.uniform(-6, 6, (40, 4))
    segs[:5, 2:] = segs[:5, :2] + rng.uniform(-1e-3, 1e-3, (5, 2))  # short ones
    segs[5, 2:] = segs[5, :2]  # a point
    discs = np.column_stack([rng.uniform(-6, 6, (30, 2)), rng.uniform(0.05, 0.8, 30)])
    origins = rng.uniform(-6, 6, (n_robots, 2))
    origins[0] = discs[0, :2] + 0.3 * discs[0, 2]  # inside a disc
    origins[1] = segs[7, :2] + 0.37 * (segs[7, 2:] - segs[7, :2])  # on a segment
    origins[2] = segs[8, :2] - 0.5 * (segs[8, 2:] - segs[8, :2])  # on a segment's line, beyond it
    origins[3] = segs[9, :2]  # at a segment's end
    robots = np.column_stack([origins + rng.normal(0, 0.02, origins.shape), np.full(n_robots, 0.105)])
    robots[4, :2] = origins[5] + [0.1, 0.0]  # a teammate overlapping a robot's centre
    offsets = np.concatenate([np.linspace(-np.pi, np.pi, 72, endpoint=False), np.linspace(-0.6, 0.6, 64)])
    heading = rng.uniform(-np.pi, np.pi, n_robots)
    heading[6] = np.pi  # rays exactly at the bins' seam
    angles = heading[:, None] + offsets[None, :]
    # rays aimed exactly at a disc's tangent and at segment ends
    angles[7, 0] = np.arctan2(discs[1, 1] - origins[7, 1], discs[1, 0] - origins[7, 0]) + np.arcsin(discs[1, 2] / np.hypot(*(discs[1, :2] - origins[7])))
    angles[7, 1] = np.arctan2(segs[10, 1] - origins[7, 1], segs[10, 0] - origins[7, 0])
    angles[7, 2] = np.arctan2(segs[10, 3] - origins[7, 1], segs[10, 2] - origins[7, 0])
    return origins, angles, segs, discs, robots


def test_the_angular_cull_gives_every_pair_s_distances_bit_for_bit():
    rng = np.random.default_rng(3)
    for trial in range(40):
        origins, angles, segs, discs, robots = _random_scene(rng, 12, 136)
        idx = np.arange(len(origins))
        for rmax in (3.5, 20.0):
            want = _cast_every_pair(origins, angles, segs, discs, robots, idx, rmax)
            got = geometry._cast(origins, angles, segs, discs, robots, idx, rmax)
            for w, g in zip(want, got):
                assert np.array_equal(w, g), f"trial {trial}, range {rmax}: {np.argwhere(w != g)[:5]}"
        assert np.isfinite(want[0]).any() and np.isfinite(want[1]).any()


def test_the_cull_s_arctangent_is_within_its_stated_error():
    """The ray cull widens every disc's interval by ``_ATAN_ERR``: the approximation must stay
    within it everywhere (here on random directions at every scale, the axes and the diagonals)."""
    rng = np.random.default_rng(0)
    ang = np.concatenate([rng.uniform(-np.pi, np.pi, 400_000), np.arange(-4, 5) * np.pi / 4, np.arange(-4, 5) * np.pi / 4 + 1e-12])
    r = 10.0 ** rng.uniform(-6, 2, ang.size)
    y, x = r * np.sin(ang), r * np.cos(ang)
    got = np.array([geometry._atan2_approx(a, b) for a, b in zip(y, x)])
    err = np.abs((got - np.arctan2(y, x) + np.pi) % (2 * np.pi) - np.pi)
    assert err.max() < geometry._ATAN_ERR / 10, err.max()


def test_the_cull_keeps_the_rays_along_a_segment_s_line():
    """An origin on a segment's line beyond its end, a ray along the line away from it: the
    plain test's terms are rounding alone there and report a hit (0.5 m here), so the cull
    must test that ray as the plain test does (a case found in review)."""
    segs = np.array([[0.8583579687571312, -2.1375673070886942, 1.1316003623963615, -1.9450652939144009],
                     [2.0, 5.0, 4.0, 5.0], [2.0, 1.0, 2.0, 3.0]])
    origins = np.array([[1.193415592972836, -1.9015158425561471], [0.5, 5.0], [2.0, 0.25]])
    a = 0.6137464364418369
    angles = np.array([[a, a + 2 * np.pi, a + np.pi, 0.0, np.pi, -np.pi, 3 * np.pi, np.pi / 2]] * 3)
    none = np.zeros((0, 3))
    idx = np.full(3, -1)
    want = _cast_every_pair(origins, angles, segs, none, none, idx, 20.0)
    got = geometry._cast(origins, angles, segs, none, none, idx, 20.0)
    assert np.array_equal(want[0], got[0]), (want[0], got[0])
    assert np.isfinite(want[0]).sum() >= 3


def test_the_cull_s_shared_ray_order_gives_every_pair_s_distances_bit_for_bit():
    """A robot's rays ``heading + offsets`` sorted once by their offsets, each robot's
    primitives binned in its own frame (:func:`deform_env.geometry._cast_shared`, as the sensors
    call it): the distances of testing every pair, at headings of every size, past the
    shared frame's bound too, where a robot sorts its own rays."""
    rng = np.random.default_rng(11)
    offsets = np.concatenate([np.linspace(-np.pi, np.pi, 72, endpoint=False), np.linspace(-0.6, 0.6, 64)])
    for trial in range(30):
        origins, _, segs, discs, robots = _random_scene(rng, 12, 136)
        heading = rng.uniform(-np.pi, np.pi, 12) + 2 * np.pi * rng.integers(-3, 4, 12)
        heading[6] = np.pi  # rays exactly at the bins' seam
        heading[7] = np.arctan2(discs[1, 1] - origins[7, 1], discs[1, 0] - origins[7, 0]) - offsets[0]  # at a disc's centre
        heading[8] = 0.5 * np.pi - offsets[100]
        heading[9] = rng.uniform(0.5, 1.0) * geometry._SHARED_FRAME_MAX * rng.choice([-1, 1])
        heading[10] = rng.uniform(1.0, 3.0) * geometry._SHARED_FRAME_MAX * rng.choice([-1, 1])  # sorts its own rays
        angles = heading[:, None] + offsets[None, :]
        idx = np.arange(len(origins))
        for rmax in (3.5, 20.0):
            want = _cast_every_pair(origins, angles, segs, discs, robots, idx, rmax)
            got = geometry._cast_shared(origins, angles, segs, discs, robots, idx, rmax, heading, offsets, np.zeros((0, 2)))
            for w, g in zip(want, got):
                assert np.array_equal(w, g), f"trial {trial}, range {rmax}: {np.argwhere(w != g)[:5]}"
        assert np.isfinite(want[0]).any() and np.isfinite(want[1]).any()


def test_each_robot_s_gap_to_its_closest_teammate_is_the_plain_minimum_bit_for_bit():
    """:func:`deform_env.geometry._clearances` takes each pair once and the root of the least
    squared distance; the gaps must be those of every ordered pair's ``sqrt(d2) - 2 r``,
    coincident robots and a lone robot included."""
    rng = np.random.default_rng(5)
    caps = np.array([[0.0, 0.0, 5.0, 0.0, 0.1]])
    bounds = np.array([[-9.0, -9.0], [9.0, 9.0]])
    for n in (1, 2, 3, 12, 50):
        for trial in range(20):
            p = rng.uniform(-5, 5, (n, 2)) * rng.uniform(1e-3, 1.0)
            if n > 2:
                p[2] = p[1]
            _, got = geometry._clearances(p, caps, np.zeros((0, 6)), bounds, 0.105)
            want = np.full(n, np.inf)
            for i in range(n):
                for j in range(n):
                    if j != i:
                        want[i] = min(want[i], np.sqrt((p[i, 0] - p[j, 0]) ** 2 + (p[i, 1] - p[j, 1]) ** 2) - 2 * 0.105)
            assert got.tobytes() == want.tobytes(), (n, trial)
