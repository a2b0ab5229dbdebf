"""The ego-v2 feature map: the way round seen obstacles to the look-ahead point, in every
pipeline that computes features (imitation, the VecEnv adapters, the ``sb3:`` loader)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import deform_env
from deform_env.registry import make_policy
from deform_env.rollout import RecordTeam, rollout
from deform_policies.deform.config import RecoveryConfig
from deform_policies.deform.recovery import segment_clearance
from deform_policies.features import FEATURE_MAPS, WayFeatures, ego_features, episode_features, feature_map, feature_size


@pytest.fixture(scope="module")
def maze_episode():
    """300 steps of the path follower in a maze world (validation seed 812: it has detours)."""
    env = deform_env.parallel_env(scenario="random_maze", num_robots=4, max_cycles=300)
    rec = RecordTeam()
    rollout(env, make_policy("path-follower"), 812, hooks=[rec])
    return env.team_spec, rec.arrays()


def test_the_maps_are_known_by_name_and_an_unknown_one_is_refused():
    env = deform_env.parallel_env(scenario="open")
    env.reset(seed=0)
    assert FEATURE_MAPS == ("ego-v1", "ego-v2")
    assert isinstance(feature_map("ego-v2", env.team_spec), WayFeatures)
    with pytest.raises(ValueError, match="ego-v3.*known: ego-v1, ego-v2"):
        feature_map("ego-v3", env.team_spec)


def test_where_every_line_is_clear_ego_v2_is_ego_v1(maze_episode):
    spec, d = maze_episode
    v1 = ego_features(spec, d["obs"], d["index"])
    v2 = episode_features("ego-v2", spec, d["obs"], d["index"])
    assert v1.shape == v2.shape == (len(d["obs"]), feature_size(spec)) and v2.dtype == np.float32
    same = np.all(v1 == v2, axis=1)
    at = 2 + 5 * (spec.num_robots - 1)
    # only the look-ahead block ever differs, and only where a seen obstacle stands in the way
    assert np.array_equal(np.delete(v1, [at, at + 1], axis=1), np.delete(v2, [at, at + 1], axis=1))
    assert same.mean() > 0.5 and (~same).sum() >= 20, (same.mean(), (~same).sum())


def test_the_way_goes_round_what_blocks_the_straight_line(maze_episode):
    """Each robot-step where ego-v2 differs: the straight line to the look-ahead point passes a
    seen point within the planner's clearance, and the line to the way point does not (or the
    way is the grid path's first cell, next to the robot)."""
    spec, d = maze_episode
    fmap, rc = WayFeatures(spec), RecoveryConfig()
    index = d["index"].astype(int)
    starts = np.flatnonzero(np.r_[True, index[1:] <= index[:-1]])
    ends = np.r_[starts[1:], len(index)]
    detours = 0
    for a, b in zip(starts, ends):
        obs = d["obs"][a:b].astype(np.float64)
        ways, hows = fmap.ways(obs, index[a:b])
        f = spec.layout.decode(obs)
        pts = fmap.seen_points(f["pose"][:, :2], f["pose"][:, 2], f["lidar"], f["depth"])
        for i, how in enumerate(hows):
            p, look = f["pose"][i, :2], f["lookahead"][i]
            if how == "straight":
                assert np.array_equal(ways[i], look)
                continue
            detours += 1
            assert segment_clearance(p, look, pts) < rc.clearance
            if how == "detour":
                assert segment_clearance(p, ways[i], pts) >= rc.clearance or np.hypot(*(ways[i] - p)) <= 1.5 * rc.cell
    assert detours >= 20 and fmap.detours == detours


def test_demonstrations_of_two_maps_are_kept_apart(tmp_path):
    from deform_train.imitation import Demonstrations, DemonstrationStore

    one = Demonstrations(features=np.zeros((3, 4), np.float32), actions=np.zeros((3, 2), np.float32), episode=np.zeros(3, int))
    two = Demonstrations(features=np.ones((2, 4), np.float32), actions=np.zeros((2, 2), np.float32), episode=np.zeros(2, int), feature_map="ego-v2")
    with pytest.raises(ValueError, match="different feature maps"):
        Demonstrations.concat([one, two])
    DemonstrationStore(tmp_path, "ego-v1").put("bc", one)
    with pytest.raises(ValueError, match="holds ego-v1 features, this run uses ego-v2"):
        DemonstrationStore(tmp_path, "ego-v2").get("bc")
    store = DemonstrationStore(tmp_path / "v2", "ego-v2")
    store.put("bc", two)
    back = store.get("bc")
    assert back.feature_map == "ego-v2" and np.array_equal(back["features"], two["features"])


def test_the_vector_adapter_gives_the_copies_features_under_ego_v2(monkeypatch):
    from dataclasses import replace

    import deform_train.vec_env as vec
    from deform_train.vec_env import PettingZooVecEnv, VectorVecEnv

    # a planner that sees every line within 0.6 m of a wall as blocked: ways in most steps
    wide = replace(RecoveryConfig(), clearance=0.6)
    monkeypatch.setattr(vec, "feature_map", lambda name, spec: WayFeatures(spec, wide) if name == "ego-v2" else feature_map(name, spec))
    kw = {"scenario": "random_maze", "num_robots": 4, "max_cycles": 30}
    a, b = PettingZooVecEnv(kw, copies=2, seed=812, features="ego-v2"), VectorVecEnv(kw, copies=2, seed=812, features="ego-v2")
    assert np.array_equal(a.reset(), b.reset())
    rng = np.random.default_rng(1)
    ended = detours = 0
    for t in range(40):  # one whole episode per world and the start of the next
        act = rng.uniform(-0.2, 1, (8, 2)).astype(np.float32)
        (oa, _, da, ia), (ob, _, db, ib) = a.step(act), b.step(act)
        assert np.array_equal(oa, ob) and np.array_equal(da, db), t
        detours += sum(c.fmap.detours for c in a._local) if t == 28 else 0  # the last step before the episodes end (and their maps are replaced)
        for x, y in zip(ia, ib):
            if "terminal_observation" in x:
                ended += 1
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])
    assert ended == 8 and detours > 0


def test_a_model_trained_on_ego_v2_acts_on_ego_v2(tmp_path):
    from deform_train.imitation import _model_for
    from deform_train.ppo import PPOSettings

    model = _model_for("corridor", 4, 0, PPOSettings(), "deepsets")
    model.save(tmp_path / "m.zip")
    (tmp_path / "m.json").write_text(json.dumps({"features": "ego-v2", "net": "deepsets"}))
    pol = make_policy(f"sb3:{tmp_path / 'm.zip'}")
    env = deform_env.parallel_env(scenario="random_maze", max_cycles=5)
    obs, _ = env.reset(seed=812)
    pol.reset(env.team_spec, seed=812)
    assert isinstance(pol.fmap, WayFeatures)
    pol.act(obs)
    (tmp_path / "m.json").write_text(json.dumps({"features": "ego-v9"}))
    with pytest.raises(ValueError, match="trained on features 'ego-v9'"):
        make_policy(f"sb3:{tmp_path / 'm.zip'}")
