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
    alone = _steps(make_policy("pretrained:corridor"))
    ens = make_policy("mean:pretrained:corridor")
    steps = _steps(ens)
    assert len(steps) == len(alone) == 25
    for (o1, a1), (o2, a2) in zip(alone, steps):
        for a in a1:
            assert np.array_equal(o1[a], o2[a]) and np.array_equal(a1[a], a2[a]) and a2[a].dtype == np.float32


def test_the_ensemble_acts_with_the_members_mean_and_computes_the_features_once():
    ens = make_policy("mean:pretrained:corridor,pretrained:general")
    a, b = make_policy("pretrained:corridor"), make_policy("pretrained:general")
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
        make_policy("mean:pretrained:corridor,path-follower")
    with pytest.raises(ValueError, match="no model file"):
        make_policy("mean:sb3:/nonexistent/model.zip")
