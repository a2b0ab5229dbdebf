"""Same seed -> the same episode, bit for bit; different seeds -> different generated worlds."""

import numpy as np
import pytest

import deform_env
from deform_env.registry import make_policy
from deform_env.rollout import RecordActions, rollout


def _rollout(scenario, seed, steps=500, **kw):
    env = deform_env.parallel_env(scenario=scenario, max_cycles=steps, **kw)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)  # the actions are fixed; the env is what is tested
    out_obs, out_rew = [np.stack([obs[a] for a in env.possible_agents])], []
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 2) for a in env.agents}
        obs, rew, _, _, _ = env.step(acts)
        if obs:
            out_obs.append(np.stack([obs[a] for a in env.possible_agents]))
        out_rew.append([rew[a] for a in env.possible_agents])
    return np.array(out_obs), np.array(out_rew), env


@pytest.mark.parametrize("scenario", ["corridor", "random_corridor"])
def test_same_seed_same_episode(scenario):
    o1, r1, _ = _rollout(scenario, seed=7)
    o2, r2, _ = _rollout(scenario, seed=7)
    assert o1.shape[0] == 501
    assert np.array_equal(o1, o2)
    assert np.array_equal(r1, r2)


def test_sensor_noise_is_seeded():
    from deform_env.sensors import LidarConfig

    kw = dict(lidar=LidarConfig(noise_std=0.02))
    o1, _, _ = _rollout("corridor", 5, steps=50, **kw)
    o2, _, _ = _rollout("corridor", 5, steps=50, **kw)
    o3, _, _ = _rollout("corridor", 6, steps=50, **kw)
    assert np.array_equal(o1, o2)
    assert not np.array_equal(o1, o3)


@pytest.mark.parametrize("family", ["random_corridor", "random_forest"])
def test_different_seeds_different_worlds(family):
    env = deform_env.parallel_env(scenario=family)
    worlds = []
    for seed in (0, 1, 2):
        env.reset(seed=seed)
        worlds.append(env.scenario.to_dict()["obstacles"])
    assert worlds[0] != worlds[1] and worlds[1] != worlds[2]
    env.reset(seed=1)
    assert env.scenario.to_dict()["obstacles"] == worlds[1]


@pytest.mark.parametrize("policy", ["path-follower", "random"])
def test_shipped_policies_are_deterministic(policy):
    def run():
        rec = RecordActions()
        rollout(deform_env.parallel_env(scenario="corridor", max_cycles=200), make_policy(policy), seed=4, hooks=[rec])
        return np.array(rec.actions)

    assert np.array_equal(run(), run())


def test_pettingzoo_parallel_seed_test():
    from pettingzoo.test import parallel_seed_test

    from deform_env import formation_v0

    parallel_seed_test(lambda: formation_v0.parallel_env(scenario="random_forest", max_cycles=100), num_cycles=100)
