"""Contacts stop the robots; collision events are counted from pymunk's handlers."""

import numpy as np

import deform_env
from deform_env.physics import PhysicsConfig, World
from deform_env.scenarios import Box, Cylinder, Wall

WALL = Wall((1.0, -2.0), (1.0, 2.0), 0.15)  # inner face at x = 0.925
R = 0.105


def _world(obstacles, positions, headings, **cfg):
    return World(obstacles, np.array([[-3.0, -3.0], [3.0, 3.0]]), np.array(positions, float), np.array(headings, float), config=PhysicsConfig(**cfg))


def test_robot_driven_into_wall_is_stopped_and_counted():
    w = _world([WALL], [[0.0, 0.0]], [0.0])
    events, deepest = 0, 0.0
    for _ in range(100):  # 10 s at full speed: 2.2 m of commanded travel
        ev, _ = w.step(np.array([0.22]), np.array([0.0]))
        events += int(ev[0])
        deepest = max(deepest, w.positions[0, 0] - (0.925 - R))
    assert events == 1  # one contact, not one per sub-step
    assert deepest < 0.003  # never 3 mm into the wall (2.0 mm measured at full speed)
    assert w.positions[0, 0] > 0.925 - R - 0.01  # it really got there


def test_push_of_a_teammate_into_a_wall_does_not_penetrate():
    w = _world([WALL], [[0.0, 0.0], [-0.4, 0.05]], [0.0, 0.0])
    deepest, rr = 0.0, np.inf
    rr_events = 0
    for _ in range(100):
        _, ev = w.step(np.array([0.22, 0.22]), np.zeros(2))
        rr_events += int(ev.sum())
        p = w.positions
        deepest = max(deepest, p[:, 0].max() - (0.925 - R))
        rr = min(rr, np.linalg.norm(p[0] - p[1]))
    assert deepest < 0.01
    assert rr > 2 * R - 0.01  # they never pass through each other
    assert rr_events >= 2  # counted for both robots of the pair


def test_head_on_robots_do_not_pass_through():
    w = _world([], [[-1.0, 0.0], [1.0, 0.0]], [0.0, np.pi])
    for _ in range(150):
        w.step(np.array([0.22, 0.22]), np.zeros(2))
        p = w.positions
        assert p[0, 0] < p[1, 0]
        assert np.linalg.norm(p[0] - p[1]) > 2 * R - 0.01


def test_bounds_are_a_hard_boundary():
    w = _world([], [[2.5, 0.0]], [0.0])
    for _ in range(100):
        w.step(np.array([0.22]), np.zeros(1))
    assert w.positions[0, 0] <= 3.0 - R + 0.01


def test_free_motion_follows_the_unicycle_model():
    w = _world([], [[0.0, 0.0]], [0.0])
    for _ in range(50):
        w.step(np.array([0.2]), np.array([0.5]))
    r, th = 0.2 / 0.5, 0.5 * 5.0
    expected = np.array([r * np.sin(th), r * (1 - np.cos(th))])
    assert np.linalg.norm(w.positions[0] - expected) < 0.02
    assert abs(((w.headings[0] - th + np.pi) % (2 * np.pi)) - np.pi) < 0.02


def test_static_shapes_block_robots():
    """A robot driven straight at a box or a cylinder stops in front of it: it is never more than
    3 mm inside the shape, ends touching its near side (within 1 cm) and is never beyond it."""
    from deform_env.geometry import ObstacleSet

    for ob, near in ((Box((1.0, 0.0), (0.5, 0.5), 0.0), 0.75), (Cylinder((1.0, 0.0), 0.3), 0.7)):
        w = _world([ob], [[0.0, 0.0]], [0.0])
        shape = ObstacleSet.from_obstacles([ob], np.array([[-3, -3], [3, 3]]))
        xs, gaps = [], []
        for _ in range(80):  # 8 s at full speed: 1.76 m of commanded travel, 0.65 m to the contact
            w.step(np.array([0.22]), np.zeros(1))
            xs.append(w.positions[0, 0])
            gaps.append(shape.signed_distance(w.positions, include_bounds=False)[0] - R)
        kind = type(ob).__name__
        assert min(gaps) > -0.003, f"{kind}: {-min(gaps) * 1000:.1f} mm inside"
        assert max(xs) < near - R + 0.003, f"{kind}: got to x = {max(xs):.3f}, beyond its near side"
        assert abs(w.positions[0, 1]) < 0.005 and near - R - 0.01 < xs[-1], f"{kind}: stopped at {w.positions[0]}, not at the contact"
        assert np.ptp(xs[-20:]) < 0.002  # and stays there
    # a slanted face: the frictionless robot may slide along it, but never into the box
    w = _world([Box((1.0, 0.0), (0.5, 0.5), 30.0)], [[0.0, 0.0]], [0.0])
    shape = ObstacleSet.from_obstacles([Box((1.0, 0.0), (0.5, 0.5), 30.0)], np.array([[-3, -3], [3, 3]]))
    for _ in range(80):
        w.step(np.array([0.22]), np.zeros(1))
        assert shape.signed_distance(w.positions, include_bounds=False)[0] > R - 0.003


def test_env_reports_collisions_in_infos():
    env = deform_env.parallel_env(scenario="corridor", max_cycles=400)
    env.reset(seed=0)
    total = 0
    for _ in range(400):
        if not env.agents:
            break
        # straight ahead at full speed: the funnel narrows onto the outer robots
        _, _, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        total += sum(i["collisions"]["obstacle"] + i["collisions"]["robot"] for i in infos.values())
    ep = infos["robot_0"]["episode"]
    assert total > 0
    assert ep["robot_obstacle_collisions"] + 2 * ep["robot_robot_collisions"] == total
    assert ep["success"] is False


def test_bound_touching_count_follows_the_contacts():
    """``bind_touching``: the batch's entry holds the number of touching pairs at every step, as
    ``touching`` and ``in_contact`` see them: two robots driven into the wall one behind the
    other (up to three pairs: each robot with the wall, and the two robots), turned about and
    driven apart again (none)."""
    w = _world([WALL], [[0.0, 0.0], [-0.4, 0.05]], [0.0, 0.0])
    buf = np.full(3, -1, np.int64)
    w.bind_touching(buf[1:2])
    assert buf.tolist() == [-1, 0, -1]
    counts = []
    for t in range(150):
        if t < 60:  # both into the wall
            v, wr = [0.22, 0.22], [0.0, 0.0]
        elif t < 81:  # turned about on the spot (3.15 rad)
            v, wr = [0.0, 0.0], [1.5, 1.5]
        else:  # away from the wall, the front robot slower: they come apart
            v, wr = [0.1, 0.22], [0.0, 0.0]
        w.step(np.array(v), np.array(wr))
        obst, mate = w.in_contact()
        pairs = int(obst.sum()) + int(mate.all())  # each robot with the wall, and the pair of robots
        assert buf[1] == pairs and (buf[1] > 0) == w.touching, t
        counts.append(int(buf[1]))
    assert buf[0] == buf[2] == -1
    assert max(counts) == 3 and counts[-1] == 0 and counts.index(3) < len(counts) - 1 - counts[::-1].index(3)


def test_an_unbound_world_leaves_the_batch_entry_alone():
    """A batch unbinds a world before it drops it: when the garbage collector frees the world's
    space later, pymunk calls its ``separate`` handlers for the pairs still touching, and the
    count they write must not land in the entry the world's successor holds."""
    import gc

    buf = np.zeros(1, np.int64)
    old = _world([WALL], [[0.0, 0.0], [-0.4, 0.05]], [0.0, 0.0])
    old.bind_touching(buf)
    for _ in range(60):
        old.step(np.array([0.22, 0.22]), np.zeros(2))
    assert buf[0] == 3
    old.unbind_touching()
    new = _world([WALL], [[0.0, 0.0], [-0.4, 0.05]], [0.0, 0.0])
    new.bind_touching(buf)
    for _ in range(60):
        new.step(np.array([0.22, 0.22]), np.zeros(2))
    assert buf[0] == 3
    del old
    gc.collect()
    obst, mate = new.in_contact()
    assert buf[0] == int(obst.sum()) + int(mate.all()) == 3


def test_a_pickled_world_keeps_its_collision_books():
    """A copy pickled while a robot touches the wall clears that contact when the robot drives
    away, and counts the next one on that robot alone, as the original does (the books key
    pairs by shape index, not by object id)."""
    import pickle

    w = _world([WALL], [[0.0, 0.0], [-1.0, -1.5]], [0.0, 0.0])
    for _ in range(60):
        w.step(np.array([0.22, 0.0]), np.zeros(2))
    assert w.in_contact()[0].tolist() == [True, False]
    twin = pickle.loads(pickle.dumps(w))
    assert twin.in_contact()[0].tolist() == [True, False]
    for x in (w, twin):
        for _ in range(21):  # turned about
            x.step(np.zeros(2), np.array([1.5, 0.0]))
        for _ in range(30):  # and away from the wall
            x.step(np.array([0.22, 0.0]), np.zeros(2))
        assert not x.touching and not x.in_contact()[0].any()
        for _ in range(21):
            x.step(np.zeros(2), np.array([1.5, 0.0]))
        events = np.zeros(2, np.int64)
        for _ in range(60):  # back into the wall: one new event, robot 0's
            events += x.step(np.array([0.22, 0.0]), np.zeros(2))[0]
        assert events.tolist() == [1, 0] and x.in_contact()[0].tolist() == [True, False]
