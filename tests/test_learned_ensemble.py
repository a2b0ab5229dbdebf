"""``mean:KEY,KEY`` (EnsemblePolicy): the mean action of several learned models."""

from __future__ import annotations

import numpy as np
import pytest

import deform_env
from deform_env.registry import make_policy


def _steps(policy, n=25, seed=810):
    """The observations and the policy's actions over ``n`` steps of corridor (the policy drives)."""
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    obs, _ = env.reset(seed=seed)
    policy.reset(env.team_spec, seed)
    out = []
    for _ in range(n):
        act = policy.act(obs)
        out.append((obs, act))
        obs, *_ = env.step(act)
        if not env.agents:
            break
    return out


def test_an_ensemble_of_one_model_acts_as_that_model():
    alone = _steps(make_policy("pretrained:corridor-1"))
    ens = make_policy("mean:pretrained:corridor-1")
    steps = _steps(ens)
    assert len(steps) == len(alone) == 25
    for (o1, a1), (o2, a2) in zip(alone, steps):
        for a in a1:
            assert np.array_equal(o1[a], o2[a]) and np.array_equal(a1[a], a2[a]) and a2[a].dtype == np.float32


def test_the_ensemble_acts_with_the_members_mean_and_computes_the_features_once():
    ens = make_policy("mean:pretrained:corridor-1,pretrained:general-1")
    a, b = make_policy("pretrained:corridor-1"), make_policy("pretrained:general-1")
    steps = _steps(ens, n=15)
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    env.reset(seed=810)
    for m in (a, b):
        m.reset(env.team_spec, 810)
    calls = []
    shared = ens.members[0].fmap
    fmap_call = type(shared).__call__

    def counting(self, *args):
        calls.append(self)
        return fmap_call(self, *args)

    for obs, act in steps:
        want_a, want_b = a.act(obs), b.act(obs)
        for agent in act:
            assert np.array_equal(act[agent], np.mean([want_a[agent], want_b[agent]], axis=0).astype(np.float32))
        assert any(not np.array_equal(want_a[x], want_b[x]) for x in act)  # the members differ: a real mean
    type(shared).__call__ = counting
    try:
        ens.act(steps[0][0])
    finally:
        type(shared).__call__ = fmap_call
    assert len(calls) == 1, "both members take ego-v1: one feature computation per step"


def test_bad_members_are_refused_by_name():
    with pytest.raises(ValueError, match="needs the keys"):
        make_policy("mean:")
    with pytest.raises(ValueError, match="not a learned model"):
        make_policy("mean:pretrained:corridor-1,path-follower")
    with pytest.raises(ValueError, match="no model file"):
        make_policy("mean:sb3:/nonexistent/model.zip")


def test_the_shipped_ensembles_are_the_mean_of_their_members_in_one_stacked_network():
    """``pretrained:corridor`` is the mean of ``corridor-1..3`` (its sidecar lists them), the
    three run as one stacked network, and its actions are the mean of the three members' own,
    each acting alone, bit for bit; an ensemble refuses sampled actions."""
    from deform_policies.learned import EnsemblePolicy, pretrained_info, pretrained_policy

    ens = make_policy("pretrained:corridor")
    assert isinstance(ens, EnsemblePolicy) and pretrained_info("corridor")["members"] == ["corridor-1", "corridor-2", "corridor-3"]
    assert len(ens.groups) == 1 and ens.groups[0][1] == [0, 1, 2] and ens.groups[0][2].size == 3
    steps = _steps(ens, n=20)
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    env.reset(seed=810)
    alone = [make_policy(f"pretrained:corridor-{k}") for k in (1, 2, 3)]
    for m in alone:
        m.reset(env.team_spec, 810)
    for obs, act in steps:
        own = [m.act(obs) for m in alone]
        for a in act:
            assert np.array_equal(act[a], np.mean([o[a] for o in own], axis=0).astype(np.float32))
    assert [m.path.name for m in make_policy("pretrained:general").members] == ["general-1.zip", "general-3.zip"]
    with pytest.raises(ValueError, match="is an ensemble"):
        pretrained_policy("corridor", deterministic=False)
