"""``ego_features`` (ego-v1) is its NumPy formula, bit for bit, on real and on extreme rows."""

import numpy as np
import pytest

import deform_env
from deform_policies.features import ego_features, feature_size


def _formula(spec, observations, index=None):
    """The NumPy formula ``ego_features`` computed up to package 0.5.0 (the reference)."""
    obs = np.atleast_2d(np.asarray(observations, np.float64))
    b, n = len(obs), spec.num_robots
    f = spec.layout.decode(obs)
    idx = np.arange(b) % n if index is None else np.asarray(index, int)
    x, y, th = f["pose"][:, 0], f["pose"][:, 1], f["pose"][:, 2]
    c, s = np.cos(th), np.sin(th)
    mates = f["teammates"].reshape(b, n - 1, 5)
    dx, dy = mates[..., 0] - x[:, None], mates[..., 1] - y[:, None]
    rel = np.stack([(c[:, None] * dx + s[:, None] * dy) / 3.0, (-s[:, None] * dx + c[:, None] * dy) / 3.0,
                    np.cos(mates[..., 2] - th[:, None]), np.sin(mates[..., 2] - th[:, None]), mates[..., 3] / spec.v_max], axis=-1)
    look = f["lookahead_rel"] / max(spec.lookahead, 1e-6)
    g = f["goal_rel"]
    gd = np.linalg.norm(g, axis=1, keepdims=True)
    goal = np.hstack([g / np.maximum(gd, 1e-6), np.minimum(gd, 5.0) / 5.0])
    vel = f["velocity"] / np.array([spec.v_max, spec.w_max])
    parts = [vel, rel.reshape(b, -1), look, goal]
    if spec.layout.lidar_rays:
        parts.append(f["lidar"] / spec.lidar.range_max)
    if spec.layout.depth_rays:
        parts.append(f["depth"] / spec.depth.range_max)
    parts.append(np.eye(n)[idx])
    return np.hstack(parts).astype(np.float32)


def _same(a, b):
    assert a.dtype == b.dtype == np.float32 and a.shape == b.shape
    assert np.array_equal(a.view(np.int32), b.view(np.int32))  # every bit, NaN and -0.0 included


@pytest.mark.parametrize("scenario,n", [("corridor", 4), ("random_forest", 6), ("open", 12)])
def test_features_are_the_formula_on_episodes(scenario, n):
    env = deform_env.parallel_env(scenario=scenario, num_robots=n, max_cycles=60)
    obs, _ = env.reset(seed=7)
    spec = env.team_spec
    rng = np.random.default_rng(7)
    rows = []
    while env.agents:
        rows.append(np.stack([obs[a] for a in spec.agents]))
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    batch = np.concatenate(rows)
    got = ego_features(spec, batch)
    assert got.shape == (len(batch), feature_size(spec))
    _same(got, _formula(spec, batch))
    idx = rng.integers(0, n, len(batch))
    _same(ego_features(spec, batch, idx), _formula(spec, batch, idx))
    _same(ego_features(spec, batch[3]), _formula(spec, batch[3]))  # one row


def test_features_are_the_formula_on_extreme_rows():
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    obs, _ = env.reset(seed=0)
    spec = env.team_spec
    rng = np.random.default_rng(1)
    base = np.stack([obs[a] for a in spec.agents]).astype(np.float64)
    rows = np.repeat(base, 50, axis=0) * rng.uniform(-3, 3, (200, base.shape[1]))
    sl = spec.layout.slices["goal_rel"]
    rows[:10, sl] = 0.0  # at the goal: the 1e-6 floor
    rows[10:20, sl] = rng.uniform(-1e-7, 1e-7, (10, 2))
    rows[20:30, sl] = rng.uniform(-50, 50, (10, 2))  # beyond 5 m
    rows[30, sl] = np.nan
    rows[31, :] = -0.0
    rows[32, spec.layout.slices["pose"].start + 2] = 1e6  # a heading far from [-pi, pi]
    _same(ego_features(spec, rows), _formula(spec, rows))
    _same(ego_features(spec, rows.astype(np.float32)), _formula(spec, rows.astype(np.float32)))


def test_features_refuse_bad_rows_and_indices():
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    env.reset(seed=0)
    spec = env.team_spec
    with pytest.raises(ValueError, match=r"observations must be \(B, "):
        ego_features(spec, np.zeros((2, 5)))
    with pytest.raises(ValueError, match="index must hold 2 robot indices in"):
        ego_features(spec, np.zeros((2, spec.layout.size)), [0, 4])
    with pytest.raises(ValueError, match="index must hold 2 robot indices in"):
        ego_features(spec, np.zeros((2, spec.layout.size)), [0])
