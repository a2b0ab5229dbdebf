"""Everything a controller needs is recoverable from the observation vector."""

import numpy as np
import pytest

import deform_env


def test_decode_recovers_the_team_and_the_rays():
    env = deform_env.parallel_env(scenario="obstacle_rich")
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step({a: np.array([0.5, 0.2]) for a in env.agents})
    spec = env.team_spec
    p, h = env.world.positions, env.world.headings
    for i, a in enumerate(spec.agents):
        f = spec.layout.decode(obs[a])
        assert np.allclose(f["pose"][:2], p[i], atol=1e-5) and f["pose"][2] == pytest.approx(h[i], abs=1e-6)
        mates = f["teammates"]
        for row, name in zip(mates, spec.teammates_of(a)):
            j = spec.agents.index(name)
            assert np.allclose(row[:3], [*p[j], h[j]], atol=1e-5)
        assert np.allclose(f["goal"], env.goal)
        assert np.allclose(f["lookahead"], env.lookahead_points[i], atol=1e-5)
        # lidar hit points in the world frame from the observation alone
        r = f["lidar"].astype(float)
        ang = f["pose"][2] + spec.lidar_offsets
        hits = f["pose"][:2] + r[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
        seen = r < spec.lidar.range_max - 1e-4
        d = env.obstacles.signed_distance(hits[seen])
        mate_d = np.min(np.linalg.norm(hits[seen][:, None] - np.delete(p, i, 0)[None], axis=-1), axis=1) - spec.radius
        assert np.all(np.minimum(np.abs(d), np.abs(mate_d)) < 1e-4)  # every hit lies on an obstacle or a teammate


def test_body_frame_fields_and_layout_table():
    env = deform_env.parallel_env(scenario="corridor")
    obs, _ = env.reset(seed=0)
    f = env.team_spec.layout.decode(obs["robot_0"])
    d = f["goal"] - f["pose"][:2]
    c, s = np.cos(f["pose"][2]), np.sin(f["pose"][2])
    assert np.allclose(f["goal_rel"], [c * d[0] + s * d[1], -s * d[0] + c * d[1]], atol=1e-4)
    batch = np.stack([obs[a] for a in env.agents])
    assert env.team_spec.layout.decode(batch)["teammates"].shape == (4, 3, 5)
    assert "`lidar`" in env.team_spec.layout.table()
    with pytest.raises(ValueError, match="expects"):
        env.team_spec.layout.decode(np.zeros(5))


def test_sensors_can_be_switched_off_and_resized():
    from deform_env.sensors import DepthCameraConfig, LidarConfig

    env = deform_env.parallel_env(scenario="corridor", lidar=LidarConfig(num_rays=180), depth=DepthCameraConfig(enabled=False))
    obs, _ = env.reset(seed=0)
    f = env.team_spec.layout.decode(obs["robot_0"])
    assert f["lidar"].shape == (180,) and f["depth"].shape == (0,)


def test_decode_names_a_wrong_input():
    import pytest

    env = deform_env.parallel_env(scenario="corridor")
    obs, _ = env.reset(seed=0)
    layout = env.team_spec.layout
    with pytest.raises(ValueError, match=r"obs\['robot_0'\]"):
        layout.decode(obs)
    with pytest.raises(ValueError, match=f"3 values, the layout expects {layout.size}"):
        layout.decode([1.0, 2.0, 3.0])
    assert layout.decode(obs["robot_0"])["lidar"].shape == (layout.lidar_rays,)


def test_the_observation_kernel_clips_each_component_to_its_bounds_and_counts_it():
    """``_build``'s clip: the unbounded rows (bounds at -inf, inf) clipped by numpy, and each
    robot's count of components outside the bounds (inputs far out of range, so many are)."""
    from deform_env.observations import _build

    env = deform_env.parallel_env(scenario="open", num_robots=6)
    env.reset(seed=3)
    e = env.unwrapped
    rng = np.random.default_rng(3)
    lo, hi = e._obs_lo, e._obs_hi
    for _ in range(20):
        scale = rng.uniform(0.5, 40.0)
        p = rng.normal(0, scale, (6, 2))
        h = rng.uniform(-np.pi, np.pi, 6)
        vel = rng.normal(0, scale, (6, 2))
        look = rng.normal(0, scale, (6, 2))
        lid = rng.uniform(-1, 3 * scale, (6, len(e.sensors.offsets[: e.sensors.n_lidar])))
        dep = rng.uniform(-1, 3 * scale, (6, len(e.sensors.offsets) - e.sensors.n_lidar))
        goal = rng.normal(0, scale, 2)
        raw, none = _build(p, h, vel, look, goal, lid, dep, np.full_like(lo, -np.inf), np.full_like(hi, np.inf))
        assert not none.any()
        got, count = _build(p, h, vel, look, goal, lid, dep, lo, hi)
        assert got.tobytes() == np.clip(raw, lo, hi).tobytes()
        assert np.array_equal(count, ((raw < lo) | (raw > hi)).sum(axis=1)) and count.sum() > 0
