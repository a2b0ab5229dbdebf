"""The learner's network (deform_policies.encoders.TeamEncoder) and the proximity weights of
behaviour cloning: the teammate code is a function of the set of teammates, each teammate is
tagged with the robot it is, and a DeepSets learner saves, loads and acts as an ``sb3:`` policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

import deform_env
from deform_policies.encoders import TeamEncoder, team_policy_kwargs
from deform_policies.features import ego_features, feature_size


@pytest.fixture(scope="module")
def team():
    env = deform_env.parallel_env(scenario="corridor")
    obs, _ = env.reset(seed=0)
    spec = env.team_spec
    return spec, ego_features(spec, np.stack([obs[a] for a in spec.agents]))


def _encoder(spec) -> TeamEncoder:
    import gymnasium as gym

    th.manual_seed(0)
    space = gym.spaces.Box(-np.inf, np.inf, (feature_size(spec),), np.float32)
    return TeamEncoder(space, spec.num_robots, spec.layout.lidar_rays, spec.layout.depth_rays)


def test_the_teammate_code_does_not_depend_on_the_teammates_order(team):
    spec, _ = team
    enc = _encoder(spec)
    gen = th.Generator().manual_seed(1)
    mates = th.randn(5, spec.num_robots - 1, 6, generator=gen)
    ids = th.nn.functional.one_hot(th.stack([th.randperm(spec.num_robots, generator=gen)[: spec.num_robots - 1] for _ in range(5)]), spec.num_robots).float()
    code = enc.team(mates, ids)
    for perm in ([1, 0, 2], [2, 1, 0], [1, 2, 0]):
        th.testing.assert_close(enc.team(mates[:, perm], ids[:, perm]), code)
    # a teammate's identity matters: the same rows tagged as other robots give another code
    assert not th.allclose(enc.team(mates, ids[:, [1, 2, 0]]), code)


def test_each_teammate_is_tagged_with_the_robot_it_is(team):
    spec, feats = team
    enc = _encoder(spec)
    n = spec.num_robots
    own = th.as_tensor(feats[:, -n:])
    ids = th.einsum("bi,ijk->bjk", own, enc.mate_ids).argmax(-1).numpy()
    for i, agent in enumerate(spec.agents):
        assert [spec.agents[j] for j in ids[i]] == spec.teammates_of(agent)
    out = enc(th.as_tensor(feats))
    assert out.shape == (n, enc.features_dim) and th.isfinite(out).all()


def test_the_encoder_refuses_another_layout(team):
    import gymnasium as gym

    spec, _ = team
    with pytest.raises(ValueError, match="ego-v1 layout"):
        TeamEncoder(gym.spaces.Box(-1, 1, (feature_size(spec) + 1,), np.float32), spec.num_robots, spec.layout.lidar_rays, spec.layout.depth_rays)
    with pytest.raises(ValueError, match="learner network"):
        team_policy_kwargs("transformer", 4, 72, 64)


def test_a_deepsets_learner_saves_loads_and_acts_as_an_sb3_policy(tmp_path):
    import json

    from deform_env.registry import make_policy
    from deform_train.imitation import _model_for
    from deform_train.ppo import PPOSettings

    model = _model_for("corridor", 4, 0, PPOSettings(), "deepsets")
    assert isinstance(model.policy.features_extractor, TeamEncoder)
    model.save(tmp_path / "ds.zip")
    (tmp_path / "ds.json").write_text(json.dumps({"features": "ego-v1", "net": "deepsets"}))
    pol = make_policy(f"sb3:{tmp_path / 'ds.zip'}")
    assert isinstance(pol.model.policy.features_extractor, TeamEncoder)
    env = deform_env.parallel_env(scenario="corridor", max_cycles=5)
    obs, _ = env.reset(seed=3)
    pol.reset(env.team_spec, seed=3)
    act = pol.act(obs)
    feats = ego_features(env.team_spec, np.stack([obs[a] for a in env.team_spec.agents]))
    want, _ = model.predict(feats, deterministic=True)
    # the loader computes the mean in numpy (NumpyActor): SB3's action to float32 rounding
    np.testing.assert_allclose(np.stack([act[a] for a in env.team_spec.agents]), np.clip(want, -1, 1), atol=1e-6)


def test_proximity_weights_mark_samples_near_a_teammate_or_an_obstacle(team):
    from deform_train.imitation import proximity_weights

    spec, feats = team
    f = np.repeat(feats[:1], 3, axis=0).copy()
    k = 2 + 5 * (spec.num_robots - 1) + 5
    f[:, k : k + spec.layout.lidar_rays + spec.layout.depth_rays] = 1.0  # nothing seen within range
    f[:, 2:5] = [2.0, 0.0, 1.0]  # first teammate 6 m ahead
    f[:, 7:17:5] = 2.0
    f[1, 2] = 0.1  # sample 1: a teammate 0.3 m ahead
    f[2, k + 5] = 0.1  # sample 2: a lidar return at 0.35 m
    w = proximity_weights(spec, f, near=0.6, factor=2.0)
    np.testing.assert_array_equal(w, [1.0, 3.0, 3.0])


@pytest.mark.parametrize("net", ["mlp", "deepsets", "deepsets-conv"])
def test_the_numpy_actor_computes_the_networks_mean_action(team, net):
    from deform_policies.encoders import NumpyActor
    from deform_train.imitation import _model_for
    from deform_train.ppo import PPOSettings

    spec, feats = team
    model = _model_for("corridor", 4, 0, PPOSettings(), net)
    if net == "deepsets-conv":
        assert model.policy.pi_features_extractor.lidar_conv is not None and model.policy.pi_features_extractor.depth_conv is not None
    with th.no_grad():  # move the weights away from their initial values, biases included
        for p in model.policy.parameters():
            p.add_(0.1 * th.randn(p.shape, generator=th.Generator().manual_seed(p.numel())))
    rng = np.random.default_rng(0)
    x = np.vstack([feats, np.hstack([rng.uniform(-1, 1, (8, feats.shape[1] - 4)), np.eye(4)[rng.integers(0, 4, 8)]]).astype(np.float32)])
    pol = model.policy
    with th.no_grad():
        want = pol.action_net(pol.mlp_extractor.forward_actor(pol.extract_features(th.as_tensor(x), pol.pi_features_extractor))).numpy()
    got = NumpyActor(pol)(x)
    assert got.dtype == np.float32 and got.shape == (len(x), 2)
    np.testing.assert_allclose(got, want, atol=2e-5, rtol=1e-5)


@pytest.mark.parametrize("net", ["mlp", "deepsets", "deepsets-conv"])
def test_stacked_actors_give_each_members_own_actions(team, net):
    """Three fits of one network run as one stacked network: member k's actions are its own
    NumpyActor's, bit for bit (the same products, one per member); a member of another
    architecture is refused."""
    from deform_policies.encoders import NumpyActor, StackedActors
    from deform_train.imitation import _model_for
    from deform_train.ppo import PPOSettings

    spec, feats = team
    actors = []
    for k in range(3):
        model = _model_for("corridor", 4, k, PPOSettings(), net)
        with th.no_grad():
            for p in model.policy.parameters():
                p.add_(0.1 * th.randn(p.shape, generator=th.Generator().manual_seed(p.numel() + k)))
        actors.append(NumpyActor(model.policy))
    rng = np.random.default_rng(1)
    x = np.vstack([feats, np.hstack([rng.uniform(-1, 1, (8, feats.shape[1] - 4)), np.eye(4)[rng.integers(0, 4, 8)]]).astype(np.float32)])
    got = StackedActors(actors)(x)
    assert got.dtype == np.float32 and got.shape == (3, len(x), 2)
    for k, actor in enumerate(actors):
        assert got[k].tobytes() == actor(x).tobytes(), k
    assert not np.array_equal(got[0], got[1])
    other = "mlp" if net != "mlp" else "deepsets"
    with pytest.raises(ValueError, match="StackedActors: member 1"):
        StackedActors([actors[0], NumpyActor(_model_for("corridor", 4, 0, PPOSettings(), other).policy)])


def test_the_lidar_convolution_wraps_around_and_the_depth_one_does_not():
    from deform_policies.encoders import RayConv

    th.manual_seed(0)
    lidar, depth = RayConv(72, circular=True), RayConv(64, circular=False)
    r = th.rand(3, 72)
    # a lidar scan turned by 12 rays (one pooled cell: 3 x 4) gives the same code turned by one cell
    code = lidar(r).reshape(3, 16, -1)
    turned = lidar(th.roll(r, 12, dims=1)).reshape(3, 16, -1)
    th.testing.assert_close(turned, th.roll(code, 1, dims=2))
    # the depth fan's ends are not neighbours: a return at one end leaves the far end's code unchanged
    d = th.full((1, 64), 0.9)
    near = d.clone()
    near[0, 0] = 0.05
    assert not th.allclose(depth(near)[:, :16 * 5].reshape(16, 5)[:, 0], depth(d)[:, :16 * 5].reshape(16, 5)[:, 0])
    th.testing.assert_close(depth(near).reshape(16, 5)[:, -1], depth(d).reshape(16, 5)[:, -1])
    with pytest.raises(ValueError, match="odd kernel"):
        RayConv(72, True, kernel=4)


def test_the_cli_offers_every_learner_network():
    from deform_lab.cli import build_parser
    from deform_policies.encoders import NETWORKS

    parser = build_parser()
    for net in NETWORKS:
        a = parser.parse_args(["train", "bc", "--out", "m", "--net", net])
        assert a.net == net
