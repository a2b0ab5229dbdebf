"""The compiled step kernels (deform_env/kernels.py, chipmunk.py) against the numpy / Python paths they replace."""

import pickle

import numpy as np
import pytest

import deform_env
from deform_env import kernels
from deform_env.actions import action_to_command, commands, parse_actions
from deform_env.geometry import _cast
from deform_env.guidance import GuidancePath, _project
from deform_env.rewards import RewardConfig, compute_rewards


@pytest.mark.parametrize("n", [1, 2, 4, 7, 8, 9, 12, 15, 16, 17, 50, 127, 128, 129, 300, 1000])
def test_pairwise_sum_is_numpys_sum(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        x = rng.standard_normal(n) * 10 ** rng.uniform(-3, 3, n)
        assert kernels.pairwise_sum(x) == np.sum(x)
        assert kernels.pairwise_sum(x) / n == np.mean(x)


def _project_reference(p, pts, s, hint, back, ahead):
    """The projection as it was: every segment measured, in path order."""
    out = np.empty(len(p))
    for r in range(len(p)):
        lo, hi = hint[r] - back, hint[r] + ahead
        best, best_s, any_best, any_s = np.inf, 0.0, np.inf, 0.0
        for k in range(len(pts) - 1):
            a, e = pts[k], pts[k + 1] - pts[k]
            ll = max(e[0] * e[0] + e[1] * e[1], 1e-18)
            t = min(1.0, max(0.0, ((p[r, 0] - a[0]) * e[0] + (p[r, 1] - a[1]) * e[1]) / ll))
            dx, dy = p[r, 0] - (a[0] + t * e[0]), p[r, 1] - (a[1] + t * e[1])
            d2, sk = dx * dx + dy * dy, s[k] + t * np.sqrt(ll)
            if d2 < any_best:
                any_best, any_s = d2, sk
            if lo <= sk <= hi and d2 < best:
                best, best_s = d2, sk
        out[r] = best_s if best < np.inf else any_s
    return out


def test_windowed_projection_equals_measuring_every_segment():
    rng = np.random.default_rng(0)
    for trial in range(40):
        pts = np.cumsum(rng.normal(0, 0.3, (rng.integers(2, 80), 2)), axis=0)
        if trial % 5 == 0:
            pts[3:5] = pts[3]  # a zero-length segment
        if trial % 5 == 1:  # whole metres: exact ties between segments meeting at a vertex
            pts = np.cumsum(rng.integers(-1, 2, (len(pts), 2)), axis=0).astype(float)
        path = GuidancePath.from_points(pts)
        p = pts[rng.integers(0, len(pts), 6)] + rng.normal(0, 0.5, (6, 2))
        if trial % 5 == 1:
            p = np.round(p * 2) / 2
        hint = rng.uniform(-2, path.length + 2, 6)
        for back, ahead in ((1.0, 3.0), (0.0, 0.0), (np.inf, np.inf), (0.05, 0.1)):
            got = _project(p, path.table, path.s, hint, back, ahead)
            assert np.array_equal(got, _project_reference(p, path.points, path.s, hint, back, ahead))


def test_the_projection_refuses_a_paths_points_for_its_table():
    path = GuidancePath.from_points(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]]))
    with pytest.raises(ValueError, match="table"):
        _project(np.zeros((1, 2)), path.points, path.s, np.zeros(1), 1.0, 3.0)
    assert path.table.shape == (3, 6) and np.array_equal(path.table[:, :2], path.points)


def _cast_reference(origins, angles, segs):
    """Ray-segment hits as they were computed: both quotients, then the tests."""
    out = np.full(angles.shape, np.inf)
    for i in range(len(origins)):
        for j in range(angles.shape[1]):
            dxr, dyr = np.cos(angles[i, j]), np.sin(angles[i, j])
            for k in range(len(segs)):
                px, py = segs[k, 0] - origins[i, 0], segs[k, 1] - origins[i, 1]
                ex, ey = segs[k, 2] - segs[k, 0], segs[k, 3] - segs[k, 1]
                den = dxr * ey - dyr * ex
                if den != 0.0:
                    t, s = (px * ey - py * ex) / den, (px * dyr - py * dxr) / den
                    if t >= 0.0 and 0.0 <= s <= 1.0 and t < out[i, j]:
                        out[i, j] = t
    return out


def test_ray_segment_hits_are_unchanged():
    rng = np.random.default_rng(1)
    segs = rng.uniform(-3, 3, (30, 4))
    segs[:4] = [[-1, -1, 1, -1], [1, -1, 1, 1], [1, 1, -1, 1], [-1, 1, -1, -1]]  # rays through the corners too
    origins = np.vstack([rng.uniform(-2, 2, (5, 2)), np.zeros((1, 2))])
    angles = np.vstack([rng.uniform(-np.pi, np.pi, (5, 40)), np.arange(40)[None] * np.pi / 4])
    got, _ = _cast(origins, angles, segs, np.zeros((0, 3)), np.zeros((0, 3)), np.full(len(origins), -1), 100.0)
    assert np.array_equal(got, _cast_reference(origins, angles, segs))


@pytest.mark.parametrize("per_robot", [False, True])
@pytest.mark.parametrize("n", [2, 4, 9, 50])
def test_compiled_rewards_are_compute_rewards(per_robot, n):
    rng = np.random.default_rng(n)
    cfg = RewardConfig(per_robot=per_robot, w_collision=2.5, w_formation=0.07)
    for reached in (False, True):
        prog, err, ev = rng.normal(0, 0.02, n), float(rng.uniform(0, 2)), rng.integers(0, 3, n)
        want, want_terms = compute_rewards(cfg, prog, err, ev, reached)
        got, got_terms = kernels.rewards(cfg.weights(), prog, err, ev, reached, per_robot)
        assert np.array_equal(got, want)
        assert np.array_equal(got_terms, np.stack([want_terms[k] for k in ("progress", "formation", "collision", "goal", "time")]))


def test_commands_are_parse_and_convert():
    agents = [f"robot_{i}" for i in range(3)]
    rng = np.random.default_rng(2)
    for _ in range(20):
        acts = {a: rng.uniform(-1.5, 1.5, 2).astype(np.float32) for a in agents}
        v, w, clipped = commands(acts, agents, agents, 0.22, 1.5)
        act = parse_actions(acts, agents, agents)
        v0, w0 = action_to_command(act, 0.22, 1.5)
        assert np.array_equal(v, v0) and np.array_equal(w, w0)
        assert np.array_equal(clipped, ((act < -1) | (act > 1)).sum(axis=1))
    for bad, msg in (({**acts, "robot_1": np.array([np.nan, 0.0])}, "NaN or inf"), ({"robot_0": [0, 0]}, "missing action"),
                     ({**acts, "robot_2": np.zeros(3)}, "shape"), ({**acts, "robot_9": np.zeros(2)}, "unknown agent")):
        with pytest.raises(ValueError, match=msg):
            commands(bad, agents, agents, 0.22, 1.5)


def _drive(compiled: bool):
    env = deform_env.parallel_env(scenario="corridor", num_robots=4, max_cycles=150)
    env.reset(seed=3)
    env.world._compiled = compiled
    poses, events = [], []
    for k in range(150):  # full speed, turning into the walls and each other
        acts = {a: np.array([1.0, np.sin(0.05 * k + i)], np.float32) for i, a in enumerate(env.agents)}
        _, _, _, _, infos = env.step(acts)
        poses.append(np.column_stack(env.world.pose()))
        events.append([i["collision_count"] for i in infos.values()])
    return np.array(poses), np.array(events), env.world.time


def test_compiled_drive_loop_is_pymunks_python_loop():
    pytest.importorskip("numba")
    from deform_env import chipmunk

    if not chipmunk.AVAILABLE:
        pytest.skip("the compiled drive loop is not available on this platform")
    p1, e1, t1 = _drive(True)
    p0, e0, t0 = _drive(False)
    assert e0[-1].sum() > 0  # the episode has contacts
    assert np.array_equal(p1, p0) and np.array_equal(e1, e0) and t1 == t0


@pytest.mark.parametrize("forms", [4, 12])
def test_batched_shape_choice_is_the_shape_observers(forms):
    """finish_many picks each world's closest shape as ShapeObserver does (a window of three
    shapes around the last one between full scans, for libraries of more than 8)."""
    from deform_env.episode import ShapeObserver
    from deform_env.formations import FormationLibrary

    lib = FormationLibrary.generated(forms)
    rng = np.random.default_rng(forms)
    b, n = 3, forms
    observers = [ShapeObserver(lib, lib.widest.name) for _ in range(b)]
    closest, steps = np.full(b, -1, np.int64), np.zeros(b, np.int64)
    returns = np.zeros((b, n))
    for step in range(1, 40):
        errors = rng.uniform(0, 1, (b, len(lib)))
        s0, s1 = np.zeros(b * n), rng.uniform(0, 0.01, b * n)
        none = np.zeros((b, n), np.int64)
        _, _, err, _, _ = kernels.finish_many(RewardConfig().weights(), False, s0, s1, np.full(b * n, 9.0), errors, closest, steps,
                                              none, none, np.zeros((b, 2), np.int64), 1.0, False, np.full(b, 1000), returns)
        for k, ob in enumerate(observers):
            cand = ob.candidates(step)
            _, want = ob.take(errors[k][cand], cand)
            assert err[k] == want and closest[k] == ob.closest, (step, k)


def test_culling_by_range_changes_no_reading():
    """Obstacles and teammates beyond the range are skipped; the readings equal a scan that skips nothing."""
    from deform_env.sensors import DepthCamera, Lidar, SensorSuite, _scan

    env = deform_env.parallel_env(scenario="random_forest", num_robots=30)
    env.reset(seed=4)
    rng = np.random.default_rng(3)
    suite = SensorSuite(Lidar(), DepthCamera())
    (x0, y0), (x1, y1) = env.obstacles.bounds
    for _ in range(5):
        p = np.column_stack([rng.uniform(x0 + 1, x0 + 9, 30), rng.uniform(y0 + 1, y1 - 1, 30)])
        h = rng.uniform(-np.pi, np.pi, 30)
        args = (p, h, suite.offsets, suite.rotation, env.obstacles.segments, env.obstacles.discs, 0.105)
        tail = (suite.n_lidar, *suite.limits, suite.no_return)
        assert np.array_equal(_scan(*args, suite.range_max, *tail), _scan(*args, 1e9, *tail))


def test_an_env_pickles_and_goes_on_the_same():
    """SuperSuit and worker pools copy envs by pickling; the C handles are rebuilt."""
    import pickle

    env = deform_env.parallel_env(scenario="corridor", num_robots=4, max_cycles=60)
    env.reset(seed=2)
    acts = {a: np.array([1.0, 0.4], np.float32) for a in env.possible_agents}
    for _ in range(10):
        env.step(acts)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        o1, r1, _, _, _ = env.step(acts)
        o2, r2, _, _, _ = twin.step(acts)
        assert all(np.array_equal(o1[a], o2[a]) for a in o1) and r1 == r2


@pytest.mark.skipif(__import__("numba").config.NUMBA_NUM_THREADS < 2, reason="numba has one thread here (NUMBA_NUM_THREADS)")
@pytest.mark.parametrize("scenario,n", [("open", 50), ("corridor", 12), ("corridor", 4)])
def test_two_threads_give_the_one_thread_episode(scenario, n):
    """threads=2 (the rays and the closest library shape side by side): every observation,
    reward, termination and info of 120 steps the same bit for bit, through full library
    scans (every 10 steps for N > 8) and the three-candidate steps between them."""
    runs = []
    for threads in (1, 2):
        env = deform_env.parallel_env(scenario=scenario, num_robots=n, threads=threads)
        out = [pickle.dumps(env.reset(seed=5))]
        rng = np.random.default_rng(5)
        for _ in range(120):
            out.append(pickle.dumps(env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})))
        runs.append(out)
    assert runs[0] == runs[1]


@pytest.mark.parametrize("tasks", [1, 2, 3, 5])
def test_every_cut_of_the_shared_step_gives_the_plain_one(tasks):
    """sense_closest's pieces (the search with the rays of ``lead`` robots, the others' rays
    shared evenly) cast every robot's rays once, whatever the cut: the same ranges as
    :func:`kernels.sense`, and the closest shape of ``closest_label_free``, bit for bit."""
    from deform_env.formations import closest_label_free
    from deform_env.label_free import mean_heading

    env = deform_env.parallel_env(scenario="corridor", num_robots=12)
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(5):
        env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    p0, h0 = env.pose
    p1, h1 = p0 + rng.normal(0, 0.01, p0.shape), h0 + rng.normal(0, 0.05, h0.shape)
    g, se, k = env.guidance_config, env.sensors, env.kernel_arrays
    args = (p0, h0, p1, h1, env.physics_config.dt, env.arc_lengths, k.path_table, k.path_s, g.window_back, g.window_ahead, g.lookahead,
            se.offsets, se.rotation, k.segments, k.discs, env.robot.radius, se.range_max, se.n_lidar, se.limits, se.no_return)
    want = kernels.sense(*args)
    lib = env.library
    cand = np.arange(len(lib))
    duals, cols = env.log.shapes.search(env.steps + 1, 12)[2:]
    j0, e0 = closest_label_free(p1, lib, cand, float(mean_heading(h1)), -1, (duals.copy(), cols.copy()))
    n = p1.shape[0]
    for lead in sorted({0, 1, n // 3, n - 1, n, kernels.closest_lead(n, len(cand), tasks)}):
        with kernels.numba_threads(min(tasks, __import__("numba").config.NUMBA_NUM_THREADS)):
            *got, j, err = kernels.sense_closest(*args, lib.slot_array, lib.sorted_slots, cand, -1, duals.copy(), cols.copy(), tasks, lead)
        assert all(np.array_equal(a, b) for a, b in zip(got, want)), (tasks, lead)
        assert (j, err) == (j0, e0), (tasks, lead)


def test_the_search_lead_balances_the_pieces():
    """closest_lead: every robot's rays with the search on one thread; on more, the search's
    thread takes fewer robots than an even share, none on a large library's full scan."""
    assert kernels.closest_lead(50, 3, 1) == 50
    assert 0 < kernels.closest_lead(50, 3, 2) < 25
    assert kernels.closest_lead(50, 50, 2) == 0
    assert kernels.closest_lead(4, 4, 2) == 1  # a small library's full scan costs almost nothing
    assert kernels.closest_lead(50, 3, 4) == 0


@pytest.mark.parametrize("n", [1, 4, 12, 50])
def test_a_samples_geometry_in_one_call_is_the_numpy_one(n):
    """``kernels.sample_targets``: the mean heading, the nominal slots turned by it (numba's
    ``cos`` and ``sin`` against numpy's ``rotate``) and ``oracle_path``'s points, exactly."""
    from deform_env.formations import FormationLibrary, mean_heading, rotate

    rng = np.random.default_rng(40 + n)
    slots = FormationLibrary.generated(n).formations[0].slots if n > 1 else np.zeros((1, 2))
    pts = np.cumsum(rng.normal(0, 1, (30, 2)), axis=0)
    path = GuidancePath(pts, np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]))
    for _ in range(200):
        h = rng.uniform(-np.pi, np.pi, n) * rng.choice([1e-3, 1.0, 30.0])
        p = pts[rng.integers(30)] + rng.normal(0, 2, (n, 2))
        heading, nominal, *geometry = kernels.sample_targets(h, np.ascontiguousarray(slots, dtype=np.float64), p, path.table, path.s)
        want = float(mean_heading(h))
        assert heading == want
        assert np.array_equal(nominal, rotate(slots, want))
        for got, ref in zip(geometry, kernels.oracle_path(p, path.table, path.s)):
            assert np.array_equal(got, ref)


def test_a_steps_outcome_is_the_numpy_one():
    """``kernels.outcome``: the summed events, ``(goal_dist <= goal_radius).all()`` (a robot
    exactly on the radius has arrived, NaN has not) and ``events.any()``."""
    rng = np.random.default_rng(9)
    for trial in range(500):
        n = int(rng.integers(1, 60))
        r = 0.5
        gd = rng.choice([0.1, r, np.nextafter(r, 1.0), 3.0, np.nan], n, p=[0.5, 0.3, 0.05, 0.1, 0.05]) if trial % 3 else np.full(n, r)
        eo = rng.integers(0, 2, n) * (rng.random(n) < 0.05)
        er = rng.integers(0, 3, n) * (rng.random(n) < 0.05)
        ev, reached, collided = kernels.outcome(gd, r, eo, er)
        assert np.array_equal(ev, eo + er) and ev.dtype == np.int64
        assert reached == bool((gd <= r).all()) and collided == bool((eo + er).any()), trial


def _live_meminfos() -> int:
    """numba's live allocations now (its runtime's counts, switched on by the caller)."""
    from numba.core.runtime import rtsys

    s = rtsys.get_allocation_stats()
    return s.mi_alloc - s.mi_free


@pytest.mark.parametrize("dynamics", ["pymunk", "kinematic"])
def test_the_uncounted_kernels_leak_nothing(dynamics):
    """No step leaks or keeps numba's arrays, with the kernels compiled without numba's
    reference counts (``_nrt=False``, see the kernels module's docstring) among them: over steps
    without an episode end the count of numba's live allocations stays put for the vector env
    without the metrics, and grows by one a step for the single env (its episode's trajectory
    keeps each step's pose array)."""
    import gc

    from numba.core.runtime import _nrt_python

    from deform_env.sensors import DepthCameraConfig, LidarConfig
    from deform_env.vector import VectorFormationEnv

    _nrt_python.memsys_enable_stats()
    for kw in ({}, {"lidar": LidarConfig(num_rays=12), "depth": DepthCameraConfig(enabled=False)}):
        venv = VectorFormationEnv(3, scenario="corridor", num_robots=4, metrics=False, dynamics=dynamics, **kw)
        venv.reset(seed=0)
        env = deform_env.parallel_env(scenario="corridor", num_robots=4, dynamics=dynamics, **kw)
        env.reset(seed=0)
        acts = np.random.default_rng(0).uniform(-1, 1, (40, 3, 4, 2)).astype(np.float32)
        grew = {"vector": 0, "single": 0}
        for k in range(40):
            for what in grew:
                before = _live_meminfos() if k >= 10 else 0
                if what == "vector":
                    venv.step(acts[k])
                else:
                    env.step({a: acts[k, 0, i] for i, a in enumerate(env.possible_agents)})
                if k >= 10:
                    gc.collect()
                    grew[what] += _live_meminfos() - before
        case = f"{dynamics}, {kw or 'our sensors'}"
        assert grew["vector"] == 0, f"the vector env's live numba allocations grew by {grew['vector']} over 30 steps ({case})"
        assert grew["single"] == 30, f"the single env's live numba allocations grew by {grew['single']} over 30 steps, not 30 ({case})"
