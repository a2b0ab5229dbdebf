"""VectorFormationEnv: each of B worlds is exactly a parallel_env with its seed and actions."""

import numba
import numpy as np
import pytest

import deform_env
from deform_env.vector import VectorFormationEnv


def _steer(layout, obs):
    """Full speed toward the observed look-ahead point, ``(..., N, 2)`` actions from ``(..., N, size)``."""
    rel = obs[..., layout.slices["lookahead_rel"]]
    return np.stack([np.ones(rel.shape[:-1]), np.clip(1.5 * np.arctan2(rel[..., 1], rel[..., 0]), -1, 1)], -1).astype(np.float32)


def _compare(b, n, scenario, metrics, steps, max_cycles, actions="random", seed=10, threads=1, events=None, dynamics="pymunk", **env_kw):
    venv = VectorFormationEnv(b, scenario=scenario, num_robots=n, max_cycles=max_cycles, metrics=metrics, threads=threads, dynamics=dynamics, **env_kw)
    obs, _ = venv.reset(seed=seed)
    envs = [deform_env.parallel_env(scenario=scenario, num_robots=n, max_cycles=max_cycles, dynamics=dynamics, **env_kw) for _ in range(b)]
    for k, e in enumerate(envs):
        o, _ = e.reset(seed=seed + k)
        assert np.array_equal(obs[k], np.stack([o[a] for a in e.possible_agents]))
    rng = np.random.default_rng(0)
    ended = []
    for t in range(steps):
        act = rng.uniform(-1.2, 1.2, (b, n, 2)).astype(np.float32) if actions == "random" else _steer(venv.layout, obs)
        obs, rew, term, trunc, info = venv.step(act)
        if events is not None:
            events.append(int(info["collisions_obstacle"].sum() + info["collisions_robot"].sum()))
        for k, e in enumerate(envs):
            o, r, te, tr, inf = e.step({a: act[k, i] for i, a in enumerate(e.possible_agents)})
            done = bool(term[k] or trunc[k])
            last = info["final_obs"][k] if done else obs[k]
            assert np.array_equal(last, np.stack([o[a] for a in e.possible_agents])), (t, k)
            assert np.array_equal(rew[k], np.array([r[a] for a in e.possible_agents])), (t, k)
            assert (term[k], trunc[k]) == (te["robot_0"], tr["robot_0"]), (t, k)
            assert info["formation_error"][k] == inf["robot_0"]["formation_error"]
            assert np.array_equal(info["clearance"][k], [inf[a]["clearance"] for a in e.possible_agents])
            assert np.array_equal(info["collisions_obstacle"][k], [inf[a]["collisions"]["obstacle"] for a in e.possible_agents])
            assert np.array_equal(info["collisions_robot"][k], [inf[a]["collisions"]["robot"] for a in e.possible_agents])
            assert np.array_equal(info["in_contact"][k], [inf[a]["in_contact"] for a in e.possible_agents]), (t, k)
            if done:
                ref, got = inf["robot_0"]["episode"], info["episode"][k]
                assert got["returns"] == [inf[a]["episode"]["r"] for a in e.possible_agents]
                keys = ref.keys() - {"r"} if metrics else ("l", "t", "reached_goal", "truncated", "collisions", "success")
                assert {key: got[key] for key in keys} == {key: ref[key] for key in keys}
                ended.append((k, t, bool(term[k])))
                o, _ = e.reset()  # the world goes on with its own random stream
                assert np.array_equal(obs[k], np.stack([o[a] for a in e.possible_agents]))
    return ended


@pytest.mark.slow
@pytest.mark.parametrize("metrics", [True, False])
def test_three_worlds_are_three_parallel_envs_over_whole_episodes(metrics):
    ended = _compare(3, 4, "random_forest", metrics, 130, 60)
    assert len(ended) == 6  # two whole episodes per world, the second in a new generated world


@pytest.mark.parametrize("metrics", [True, False])
def test_three_worlds_reach_the_goal_as_parallel_envs_do(metrics):
    ended = _compare(3, 4, "corridor", metrics, 520, None, actions="steer", seed=1)
    assert any(terminated for _, _, terminated in ended)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here (NUMBA_NUM_THREADS)")
@pytest.mark.parametrize("metrics", [True, False])
def test_two_threads_give_each_world_its_own_episode(metrics):
    """The worlds shared among two threads (pymunk driven and rays cast in parallel), with
    collisions, episode ends and autoresets: each world is still its parallel_env."""
    events: list[int] = []
    ended = _compare(3, 4, "random_forest", metrics, 160, 80, actions="steer", threads=2, events=events)
    assert len(ended) == 6 and sum(events) > 0


@pytest.mark.parametrize("metrics", [True, False])
@pytest.mark.parametrize("threads", [1, 2])
def test_kinematic_worlds_are_kinematic_parallel_envs(metrics, threads):
    """dynamics="kinematic": the batch's one compiled physics call gives each world the episode
    of its own parallel_env on the same dynamics, with collisions, contacts and autoresets
    (into generated worlds of other shape counts), on one thread or shared among two."""
    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("numba has one thread here (NUMBA_NUM_THREADS)")
    events: list[int] = []
    ended = _compare(3, 4, "random_forest", metrics, 160, 80, actions="steer", threads=threads, events=events, dynamics="kinematic")
    assert len(ended) == 6 and sum(events) > 0


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here (NUMBA_NUM_THREADS)")
@pytest.mark.parametrize("dynamics", ["pymunk", "kinematic"])
def test_many_worlds_per_thread_block_are_the_one_thread_worlds(dynamics):
    """More worlds than the threaded kernels' blocks (40 worlds, 16 blocks on two threads: the
    work arrays of a block reused from world to world, in generated worlds of several shape
    counts, with autoresets): every observation, reward and end is the one-thread batch's."""
    kw = dict(scenario="random_forest", num_robots=4, metrics=False, max_cycles=30, dynamics=dynamics)
    one, two = VectorFormationEnv(40, threads=1, **kw), VectorFormationEnv(40, threads=2, **kw)
    o1, _ = one.reset(seed=3)
    o2, _ = two.reset(seed=3)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(70):
        a = rng.uniform(-1, 1, (40, 4, 2)).astype(np.float32)
        r1, r2 = one.step(a), two.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            assert np.array_equal(x, y)
        assert np.array_equal(r1[4]["formation_error"], r2[4]["formation_error"])
        ends += int(r1[2].sum() + r1[3].sum())
    assert ends >= 40


def test_twelve_robots_pick_the_same_formation_candidates():
    assert len(_compare(3, 12, "corridor", False, 50, 25)) == 6


def test_bad_input_is_named():
    venv = VectorFormationEnv(2, scenario="corridor", num_robots=3)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 3, 2)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 3, 2\)"):
        venv.step(np.zeros((2, 4, 2)))
    a = np.zeros((2, 3, 2))
    a[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"world 1, robot_2"):
        venv.step(a)
    with pytest.raises(ValueError, match="num_envs"):
        VectorFormationEnv(0)
    from deform_env.sensors import LidarConfig

    with pytest.raises(ValueError, match="noise"):
        VectorFormationEnv(2, lidar=LidarConfig(noise_std=0.01))


def test_spaces_and_gymnasium_api():
    venv = VectorFormationEnv(4, scenario="corridor", num_robots=3)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == venv.observation_space.shape == (4, 3, venv.layout.size) and obs.dtype == np.float32
    assert venv.action_space.shape == (4, 3, 2)
    obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert rew.shape == (4, 3) and term.shape == trunc.shape == (4,) and info["reward_terms"].shape == (4, 5, 3)
    assert venv.observation_space.contains(obs)


def test_contacts_stay_right_after_a_world_is_replaced_and_the_old_one_freed():
    """An ended world's pymunk space, freed by the garbage collector whenever it runs, calls its
    ``separate`` handlers for the pairs still touching; they must not reset the contact count of
    the world that replaced it (``World.unbind_touching``), or ``in_contact`` of the metrics-off
    step says False beside a wall."""
    import gc

    venv = VectorFormationEnv(1, scenario="corridor", num_robots=4, max_cycles=300, metrics=False)
    venv.reset(seed=0)
    act = np.zeros((1, 4, 2), np.float32)
    act[..., 0] = 1.0  # straight on at full speed: into the corridor's walls in both episodes
    gc.disable()  # the first world is freed when the test says, after its successor touches
    try:
        checked = False
        for t in range(700):
            *_, info = venv.step(act)
            world = venv.envs[0].world
            if t > 300 and world.touching:
                gc.collect()
                *_, info = venv.step(act)
                truth = np.logical_or(*venv.envs[0].world.in_contact())
                assert truth.any() and np.array_equal(info["in_contact"][0], truth), t
                checked = True
                break
    finally:
        gc.enable()
    assert checked
