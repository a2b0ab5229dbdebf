"""dynamics="kinematic": pymunk's robot model in one compiled kernel, validated against pymunk."""

import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

import deform_env
from deform_env.kinematic import KinematicWorld
from deform_env.physics import World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import kinematic_validation  # noqa: E402


def _spread_team(n=6, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([[3.0 * i, 0.0] for i in range(n)]) + 2.0, rng.uniform(-np.pi, np.pi, n), rng


def test_free_motion_is_pymunk_bit_for_bit():
    """Apart, 400 periods of random commands (turns, stops, full speed): every pose, velocity
    and the simulated time are pymunk's exactly."""
    pos, hd, rng = _spread_team()
    bounds = np.array([[-40.0, -40.0], [60.0, 60.0]])
    ref, kin = World([], bounds, pos, hd), KinematicWorld([], bounds, pos, hd)
    for t in range(400):
        v, w = rng.uniform(0, 0.22, len(pos)), rng.uniform(-1.5, 1.5, len(pos))
        if t % 50 == 7:
            v[:] = 0.0
        ref.step(v, w)
        kin.step(v, w)
        assert not ref.touching
        p_ref, h_ref = ref.pose()
        p_kin, h_kin = kin.pose()
        assert np.array_equal(p_ref, p_kin) and np.array_equal(h_ref, h_kin), t
    assert np.array_equal([(b.velocity.x, b.velocity.y) for b in ref.bodies], kin._st[2])
    assert np.array_equal([b.angular_velocity for b in ref.bodies], kin._st[3])
    assert ref.time == kin.time


def test_whole_episode_without_contact_is_the_same_bit_for_bit():
    """A whole episode of the env, no contact on pymunk: every observation, reward, termination
    and info (the episode metrics included) the same on the kinematic dynamics."""
    row = kinematic_validation.run_case("random_maze", 4, 700, "steer", 400)
    assert row["first_contact"] is None and row["steps"] > 150
    assert row["first_difference"] is None and row["all_outputs_equal"]


@pytest.mark.parametrize("scenario,n,seed,policy", [
    ("corridor", 4, 700, "forward"),
    ("obstacle_rich", 5, 700, "steer"),
    ("open", 12, 701, "forward"),
    ("random_funnel", 4, 700, "steer"),
])
def test_with_contacts_within_the_stated_tolerance(scenario, n, seed, policy):
    """With contacts (walls, pillars, teammates): the poses are pymunk's until the first contact
    and stay within 1 cm of them over 200 steps replayed open loop, with the same collision
    events (the README's tolerance; measured on many more cases by
    benchmarks/kinematic_validation.py)."""
    row = kinematic_validation.run_case(scenario, n, seed, policy, 200)
    assert row["first_contact"] is not None and row["events_pymunk"] > 0
    assert row["first_difference"] is None or row["first_difference"] >= row["first_contact"]
    assert row["max_position_gap_m"] < 0.01
    assert row["max_heading_gap_rad"] < 1e-6
    assert row["events_kinematic"] == row["events_pymunk"]


def test_a_robot_driven_into_a_wall_stops_at_it():
    """Full speed into a wall for 5 s: the overlap stays under 1 cm (as pymunk's, tested in
    test_physics) and the robot does not pass."""
    from deform_env.scenarios.schema import Wall

    wall = Wall(a=(1.0, -2.0), b=(1.0, 2.0), thickness=0.1)
    kin = KinematicWorld([wall], np.array([[-3.0, -3.0], [3.0, 3.0]]), np.array([[0.0, 0.0]]), np.array([0.0]))
    events = 0
    for _ in range(50):
        events += int(kin.step(np.array([0.22]), np.array([0.0]))[0].sum())
        x = kin.positions[0, 0]
        assert x + 0.105 - (1.0 - 0.05) < 0.01
    assert events == 1 and kin.in_contact()[0][0]


def test_kinematic_world_pickles_and_keeps_going():
    pos, hd, rng = _spread_team(3)
    kin = KinematicWorld([], np.array([[-40.0, -40.0], [60.0, 60.0]]), pos, hd)
    kin.step(np.full(3, 0.2), np.full(3, 0.5))
    twin = pickle.loads(pickle.dumps(kin))
    for w in (kin, twin):
        w.step(np.full(3, 0.2), np.full(3, -0.5))
    assert np.array_equal(kin.pose()[0], twin.pose()[0])


def test_bad_dynamics_is_named():
    with pytest.raises(ValueError, match="dynamics must be one of"):
        deform_env.parallel_env(scenario="corridor", dynamics="bullet")
    with pytest.raises(ValueError, match="threads must be between 1"):
        deform_env.parallel_env(scenario="corridor", threads=0)


def test_a_batch_that_grows_keeps_its_worlds():
    """A world with more shapes than the batch has room for joins while another is mid-episode:
    the batch's arrays grow and the first world goes on as if alone (poses, contacts, events)."""
    from deform_env.kinematic import KinematicBatch
    from deform_env.scenarios.schema import Cylinder, Wall

    bounds = np.array([[-3.0, -3.0], [3.0, 3.0]])
    pos, hd = np.array([[0.0, 0.0], [0.5, 0.0]]), np.array([0.0, 0.1])
    few = [Wall(a=(1.0, -2.0), b=(1.0, 2.0), thickness=0.1)]
    many = [Cylinder(center=(-2.0 + 0.3 * k, 2.0), radius=0.05) for k in range(12)]
    clocks, events = np.zeros(2), (np.zeros((2, 2), np.int64), np.zeros((2, 2), np.int64))
    batch = KinematicBatch(2, 2, clocks, events)
    alone = KinematicWorld(few, bounds, pos, hd)
    batch.bind(0, KinematicWorld(few, bounds, pos, hd))
    batch.bind(1, KinematicWorld(few, bounds, pos + [0.0, -1.0], hd))
    rng = np.random.default_rng(3)

    def period(k):
        v, w = np.full(2, 0.22), rng.uniform(-0.3, 0.3, 2)
        alone.step(v, w)
        batch_v, batch_w = np.concatenate([v, np.full(2, 0.1)]), np.concatenate([w, np.zeros(2)])
        batch.step(batch_v, batch_w, _statics(batch))
        assert np.array_equal(batch.worlds[0].pose()[0], alone.pose()[0]), k
        assert np.array_equal(batch.worlds[0].obstacle_events, alone.obstacle_events), k
        assert [a.tolist() for a in batch.worlds[0].in_contact()] == [a.tolist() for a in alone.in_contact()], k

    for k in range(40):
        period(k)
    assert alone.touching  # at the wall by now
    batch.bind(1, KinematicWorld(many, bounds, pos + [0.0, -1.0], hd))  # more shapes than the batch had room for
    assert batch.state[6].shape[1] >= 16
    for k in range(40, 60):
        period(k)


def _statics(batch):
    worlds = batch.worlds
    caps = np.concatenate([x.obstacles.capsules for x in worlds]).reshape(-1, 5)
    boxes = np.concatenate([x.obstacles.boxes for x in worlds]).reshape(-1, 6)
    cap_off = np.concatenate([[0], np.cumsum([len(x.obstacles.capsules) for x in worlds])]).astype(np.int64)
    box_off = np.concatenate([[0], np.cumsum([len(x.obstacles.boxes) for x in worlds])]).astype(np.int64)
    return caps, cap_off, boxes, box_off, np.stack([x.obstacles.bounds for x in worlds])


def test_bad_batch_input_is_named():
    from deform_env.kinematic import KinematicBatch

    clocks, events = np.zeros(2), (np.zeros((2, 3), np.int64), np.zeros((2, 3), np.int64))
    with pytest.raises(ValueError, match="events must be"):
        KinematicBatch(2, 3, clocks, (events[0], np.zeros((3, 2), np.int64).T))
    batch = KinematicBatch(2, 3, clocks, events)
    with pytest.raises(RuntimeError, match=r"worlds \[0, 1\] are not bound"):
        batch.step(np.zeros(6), np.zeros(6), ())
    pos, hd, _ = _spread_team(3)
    bounds = np.array([[-40.0, -40.0], [60.0, 60.0]])
    with pytest.raises(ValueError, match="robots"):
        batch.bind(0, KinematicWorld([], bounds, pos[:2], hd[:2]))
    world = KinematicWorld([], bounds, pos, hd)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        world.step(np.zeros(2), np.zeros(3))
    world.step(np.zeros(3), np.zeros(3))  # still usable


def test_the_batchs_contact_query_is_the_numpy_one():
    """``KinematicBatch.contact``'s compiled query: a robot touches a shape (its row of the
    obstacle flags) or a teammate (its row or column of its world's robot flags)."""
    from deform_env.kinematic import _contact

    rng = np.random.default_rng(3)
    for b, n, shapes in ((1, 1, 4), (3, 4, 6), (5, 7, 9)):
        for p in (0.02, 0.2):
            to = rng.random((b * n, shapes)) < p
            tr = rng.random((b * n, n)) < p
            t3 = tr.reshape(b, n, n)
            want = to.reshape(b, n, -1).any(axis=2) | t3.any(axis=2) | t3.any(axis=1)
            assert np.array_equal(_contact(to, tr, b, n), want)
