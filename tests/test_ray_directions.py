"""``ray_directions="rotated"``: ranges that differ from the exact ones by rounding only, the
same episode for the same seed, and each world of the many-worlds env its own parallel_env."""

import numpy as np
import pytest
from test_vector import _compare

import deform_env
from deform_env.geometry import _SHARED_FRAME_MAX
from deform_env.sensors import RAY_DIRECTIONS, DepthCamera, Lidar, SensorSuite

#: the largest |rotated - exact| range allowed, m (``benchmarks/ray_directions_check.py``, on
#: other seeds than these, measured 5.0e-12 m at most over 2.2 million rays of the five worlds
#: below, headings up to 20 whole turns)
TOLERANCE_M = 1e-9


def _suites():
    return SensorSuite(Lidar(), DepthCamera()), SensorSuite(Lidar(), DepthCamera(), "rotated")


@pytest.mark.parametrize("scenario", ["corridor", "random_forest", "random_maze", "random_funnel", "open"])
def test_rotated_ranges_are_the_exact_ones_within_rounding(scenario):
    """Random poses in fixed and generated worlds: every range within ``TOLERANCE_M`` of the
    exact one, many of them not equal (the mode is not the exact one under another name), and
    a robot past the shared frame's bound (|heading| > 1e3 rad) reads exactly the exact ranges."""
    exact, rotated = _suites()
    env = deform_env.parallel_env(scenario=scenario, num_robots=8)
    rng = np.random.default_rng(101)
    differ = total = 0
    for seed in range(100, 104):
        env.reset(seed=seed)
        (x0, y0), (x1, y1) = env.obstacles.bounds
        for _ in range(40):
            p = np.column_stack([rng.uniform(x0, x1, 8), rng.uniform(y0, y1, 8)])
            h = rng.uniform(-np.pi, np.pi, 8) + 2 * np.pi * rng.integers(-20, 21, 8)
            h[7] = rng.uniform(1.0, 3.0) * _SHARED_FRAME_MAX * rng.choice([-1, 1])
            want = np.concatenate(exact.scan(env.obstacles, p, h, 0.105), 1)
            got = np.concatenate(rotated.scan(env.obstacles, p, h, 0.105), 1)
            gap = np.abs(got - want)
            assert gap.max() <= TOLERANCE_M, (seed, gap.max())
            assert np.array_equal(got[7], want[7])
            differ += int((gap > 0).sum())
            total += gap.size
    assert differ > total // 20, (differ, total)


def test_rotated_episodes_are_the_exact_ones_but_for_rounding():
    """The same seeds and actions with either mode: the same poses, rewards and ends (the
    physics does not read the rays), and observations within a float32 rounding of the ranges."""
    rng = np.random.default_rng(7)
    envs = [deform_env.parallel_env(scenario="random_forest", num_robots=4, max_cycles=80, ray_directions=m) for m in RAY_DIRECTIONS]
    for seed in (200, 201):
        first = [e.reset(seed=seed)[0] for e in envs]
        for a in first[0]:
            assert np.allclose(first[0][a], first[1][a], rtol=1e-6, atol=0), a
        for _ in range(80):
            act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in envs[0].agents}
            (o1, r1, t1, u1, _), (o2, r2, t2, u2, _) = (e.step(act) for e in envs)
            assert (r1, t1, u1) == (r2, t2, u2)
            assert all(np.array_equal(x, y) for x, y in zip(envs[0].pose, envs[1].pose))
            for a in o1:
                assert np.allclose(o1[a], o2[a], rtol=1e-6, atol=0), a
            if not envs[0].agents:
                break


def test_the_same_seed_gives_the_same_rotated_episode():
    runs = []
    for _ in range(2):
        env = deform_env.parallel_env(scenario="random_maze", num_robots=4, max_cycles=60, ray_directions="rotated")
        rng = np.random.default_rng(3)
        out = [env.reset(seed=31)[0]]
        while env.agents:
            out.append(env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})[:4])
        runs.append(out)
    assert len(runs[0]) == len(runs[1])
    for x, y in zip(*runs):
        assert repr(x) == repr(y)


@pytest.mark.parametrize("dynamics", ["pymunk", "kinematic"])
def test_rotated_worlds_are_rotated_parallel_envs(dynamics):
    """The many-worlds env with rotated directions: each world the parallel_env of its seed,
    bit for bit, with collisions and autoresets."""
    events: list[int] = []
    ended = _compare(3, 4, "random_forest", False, 160, 80, actions="steer", events=events, dynamics=dynamics, ray_directions="rotated")
    assert len(ended) == 6 and sum(events) > 0


@pytest.mark.parametrize("bad", ["fast", None, 1, "EXACT"])
def test_a_bad_mode_is_named(bad):
    with pytest.raises(ValueError, match="ray_directions must be one of"):
        deform_env.parallel_env(scenario="corridor", num_robots=4, ray_directions=bad)
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)  # the next env is unaffected
    env.reset(seed=0)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})


@pytest.mark.parametrize("dynamics", ["pymunk", "kinematic"])
def test_each_world_reads_its_parallel_env_s_float64_ranges(dynamics):
    """The float32 observations rarely show a rounding of the ranges, so the raw ranges too
    (each world's :meth:`~deform_env.env.FormationParallelEnv.snapshot`): every world's equal
    to its rotated parallel_env's, bit for bit, and not all equal to the exact ones."""
    from deform_env.vector import VectorFormationEnv

    kw = {"scenario": "random_forest", "num_robots": 4, "max_cycles": 50, "dynamics": dynamics, "draw_rays": True}
    venv = VectorFormationEnv(3, ray_directions="rotated", **kw)
    venv.reset(seed=40)
    singles = {m: [deform_env.parallel_env(ray_directions=m, **kw) for _ in range(3)] for m in RAY_DIRECTIONS}
    for envs in singles.values():
        for k, e in enumerate(envs):
            e.reset(seed=40 + k)
    rng = np.random.default_rng(4)
    differ = 0
    for _ in range(40):
        act = rng.uniform(-1, 1, (3, 4, 2)).astype(np.float32)
        venv.step(act)
        for m, envs in singles.items():
            for k, e in enumerate(envs):
                e.step({a: act[k, i] for i, a in enumerate(e.possible_agents)})
                got, want = venv.envs[k].snapshot(), e.snapshot()
                same = [np.array_equal(got.lidar[0], want.lidar[0]), np.array_equal(got.depth[0], want.depth[0])]
                if m == "rotated":
                    assert all(same)
                else:
                    differ += not all(same)
    assert differ > 0


@pytest.mark.skipif(__import__("numba").config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here (NUMBA_NUM_THREADS)")
def test_two_threads_read_the_one_thread_rotated_ranges():
    """threads=2 (the rays and the closest shape side by side) casts the same rotated rays."""
    envs = [deform_env.parallel_env(scenario="corridor", num_robots=12, threads=t, draw_rays=True, ray_directions="rotated") for t in (1, 2)]
    exact = deform_env.parallel_env(scenario="corridor", num_robots=12, draw_rays=True)
    for e in (*envs, exact):
        e.reset(seed=8)
    rng = np.random.default_rng(8)
    differ = 0
    for _ in range(30):
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in exact.agents}
        one, two, ex = (e.step(act) and e.snapshot() for e in (*envs, exact))
        assert np.array_equal(one.lidar[0], two.lidar[0]) and np.array_equal(one.depth[0], two.depth[0])
        differ += not np.array_equal(one.lidar[0], ex.lidar[0])
    assert differ > 0


def test_ppo_trains_on_rotated_rays(tmp_path, monkeypatch):
    """``deform train ppo --ray-directions rotated``: the worlds are built with it and the
    sidecar records it; a bad value is named before anything is built."""
    import json

    import deform_train.ppo as ppo

    seen = []
    real = ppo.VectorVecEnv

    def spy(kw, **rest):
        seen.append(dict(kw))
        return real(kw, **rest)

    monkeypatch.setattr(ppo, "VectorVecEnv", spy)
    small = ppo.PPOSettings(n_steps=16, batch_size=32, n_epochs=1, net_arch=(8, 8))
    out = tmp_path / "rot"
    ppo.train_ppo("corridor", timesteps=64, seed=0, out=out, copies=2, checkpoint_every=0, progress_bar=False, settings=small, max_cycles=20,
                  ray_directions="rotated")
    assert seen and seen[0]["ray_directions"] == "rotated"
    assert json.loads(out.with_suffix(".json").read_text())["ray_directions"] == "rotated"
    with pytest.raises(ValueError, match="ray_directions must be one of"):
        ppo.train_ppo("corridor", timesteps=64, out=tmp_path / "bad", ray_directions="fast")
