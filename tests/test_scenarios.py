"""The scenario file format: what loads, and every error naming its field."""

import copy
import json
import re

import numpy as np
import pytest

import deform_env
from deform_env.scenarios import SCENARIO_NAMES, ScenarioError, load_scenario_file, scenario_from_dict, validate_geometry

GOOD = {
    "name": "my_world",
    "bounds": [[-2.0, -3.0], [12.0, 3.0]],
    "obstacles": [
        {"kind": "wall", "a": [2.0, 1.5], "b": [9.0, 1.5], "thickness": 0.15},
        {"kind": "box", "center": [5.0, -1.8], "size": [1.0, 1.0], "yaw_deg": 10.0},
        {"kind": "cylinder", "center": [7.0, -0.5], "radius": 0.3},
    ],
    "team": {"num_robots": 3, "start": [0.0, 0.0], "heading_deg": 0.0, "formation": "line"},
    "goal": [10.5, 0.0],
}


def _bad(path, value=None, delete=False):
    d = copy.deepcopy(GOOD)
    *head, last = path
    tgt = d
    for k in head:
        tgt = tgt[k]
    if delete:
        del tgt[last]
    else:
        tgt[last] = value
    return d


def _good(tmp_path):
    p = tmp_path / "w.json"
    p.write_text(json.dumps(GOOD))
    sc = load_scenario_file(p)
    assert sc.name == "my_world" and len(sc.obstacles) == 3 and sc.team.num_robots == 3
    return sc


def test_good_file_loads_as_json_and_toml(tmp_path):
    """JSON and TOML (tomllib, in the standard library: never skipped) give the same scenario."""
    sc = _good(tmp_path)
    toml = (
        'name = "my_world"\nbounds = [[-2.0, -3.0], [12.0, 3.0]]\ngoal = [10.5, 0.0]\n'
        "[team]\nnum_robots = 3\nstart = [0.0, 0.0]\nheading_deg = 0.0\nformation = \"line\"\n"
        '[[obstacles]]\nkind = "wall"\na = [2.0, 1.5]\nb = [9.0, 1.5]\nthickness = 0.15\n'
        '[[obstacles]]\nkind = "box"\ncenter = [5.0, -1.8]\nsize = [1.0, 1.0]\nyaw_deg = 10.0\n'
        '[[obstacles]]\nkind = "cylinder"\ncenter = [7.0, -0.5]\nradius = 0.3\n'
    )
    (tmp_path / "w.toml").write_text(toml)
    assert load_scenario_file(tmp_path / "w.toml") == sc


def test_good_file_loads_as_yaml(tmp_path):
    """YAML needs PyYAML (optional): skipped without it, and only this check is."""
    sc = _good(tmp_path)
    yaml = pytest.importorskip("yaml")
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(GOOD))
    assert load_scenario_file(tmp_path / "w.yaml") == sc


def test_user_file_runs_in_the_env(tmp_path):
    p = tmp_path / "mine.json"
    p.write_text(json.dumps(GOOD))
    env = deform_env.parallel_env(scenario=str(p))
    obs, _ = env.reset(seed=0)
    assert len(obs) == 3 and env.scenario.name == "my_world"
    for _ in range(20):
        env.step({a: env.action_space(a).sample() for a in env.agents})


def test_round_trip_to_dict():
    env = deform_env.parallel_env(scenario="random_forest")
    env.reset(seed=3)
    again = scenario_from_dict(env.scenario.to_dict())
    assert again == env.scenario


@pytest.mark.parametrize(
    "path,value,delete,field",
    [
        (["obstacles", 1, "kind"], "pyramid", False, "obstacles[1].kind"),
        (["obstacles", 0, "colour"], "red", False, "obstacles[0].colour"),
        (["team", "speed"], 1.0, False, "team.speed"),
        (["extra"], 1, False, "extra"),
        (["goal"], None, True, "goal"),
        (["obstacles", 2, "radius"], -1.0, False, "obstacles[2].radius"),
        (["obstacles", 0, "a"], [1.0], False, "obstacles[0].a"),
        (["bounds"], [[1.0, 1.0], [0.0, 2.0]], False, "bounds"),
        (["team", "num_robots"], 0, False, "team.num_robots"),
        (["goal"], [float("nan"), 0.0], False, "goal[0]"),
    ],
)
def test_format_errors_name_the_field(path, value, delete, field):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_bad(path, value, delete))
    assert str(e.value).startswith(field + ":"), str(e.value)


def test_start_inside_an_obstacle():
    d = _bad(["obstacles", 2, "center"], [0.0, 0.1])
    with pytest.raises(ScenarioError, match=r"^team\.start: .*inside"):
        scenario_from_dict(d)


def test_goal_outside_the_bounds():
    with pytest.raises(ScenarioError, match=r"^goal: .*outside the bounds"):
        scenario_from_dict(_bad(["goal"], [20.0, 0.0]))


def test_goal_unreachable_for_a_single_robot():
    d = copy.deepcopy(GOOD)
    d["obstacles"].append({"kind": "wall", "a": [9.5, -3.5], "b": [9.5, 3.5], "thickness": 0.15})
    with pytest.raises(ScenarioError, match=r"^goal: unreachable"):
        scenario_from_dict(d)


def test_unknown_names_and_missing_files():
    with pytest.raises(ScenarioError, match="unknown scenario"):
        deform_env.parallel_env(scenario="no_such_world")
    with pytest.raises(ScenarioError, match="does not exist"):
        deform_env.parallel_env(scenario="missing.json")
    with pytest.raises(ScenarioError, match=r"team.formation: unknown formation 'pentagon'.*aliases .*'triangle'"):
        env = deform_env.parallel_env(scenario=_bad(["team", "formation"], "pentagon"))
        env.reset(seed=0)


def test_corridor_geometry_matches_the_paper():
    env = deform_env.parallel_env(scenario="corridor")
    env.reset(seed=0)
    world = env.obstacles
    for x, width in ((1.83, 3.47), (5.48, 2.32), (9.13, 1.18)):
        ys = np.linspace(-3, 3, 6001)
        pts = np.column_stack([np.full_like(ys, x), ys])
        free = world.signed_distance(pts, include_bounds=False) > 0
        c = int(np.argmin(np.abs(ys + 0.25)))  # the funnel's axis
        lo, hi = c, c
        while free[lo - 1]:
            lo -= 1
        while free[hi + 1]:
            hi += 1
        assert ys[hi] - ys[lo] == pytest.approx(width, abs=0.02)


@pytest.mark.parametrize("scenario", SCENARIO_NAMES)
@pytest.mark.parametrize("n", [2, 4, 12, 15])
def test_every_scenario_for_every_team_size(scenario, n):
    env = deform_env.parallel_env(scenario=scenario, num_robots=n)
    obs, _ = env.reset(seed=n)
    assert len(obs) == n
    p = env.world.positions
    assert np.all(env.obstacles.signed_distance(p) > env.robot.radius)  # never overlapping obstacles
    d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(n) * 9
    assert d.min() > 2 * env.robot.radius
    for _ in range(50):
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())


def test_generated_corridor_keeps_its_minimum_width():
    from deform_env.scenarios.generated import random_corridor

    for seed in range(5):
        sc = random_corridor(np.random.default_rng(seed), 4, min_width=1.1)
        env = deform_env.parallel_env(scenario=sc)
        env.reset(seed=0)
        # the guidance path runs through the corridor; along it the gap is at least min_width
        inner = env.path.points[(env.path.points[:, 0] > 0.2) & (env.path.points[:, 0] < 17.8)]
        clear = env.obstacles.signed_distance(inner, include_bounds=False)
        assert 2 * clear.max() >= 1.1 - 1e-6
        walls = np.array([[o.a[1], o.b[1]] for o in sc.obstacles])
        assert np.all(np.abs(walls[:6] - walls[6:]) - 0.15 >= 1.1 - 1e-9)


# ---------------------------------------------------------------------------------------------
# random_maze and random_funnel, measured from the geometry

NEW_FAMILIES = ["random_maze", "random_funnel"]


def _world(sc):
    from deform_env.geometry import ObstacleSet

    return ObstacleSet.from_obstacles(list(sc.obstacles), np.asarray(sc.bounds))


def _clearance_grid(sc, res=0.025):
    """Distance (m) from the centre of every ``res`` cell to the nearest obstacle or bound."""
    (x0, y0), (x1, y1) = sc.bounds
    gx, gy = np.meshgrid(np.arange(x0 + res / 2, x1, res), np.arange(y0 + res / 2, y1, res), indexing="ij")
    clear = _world(sc).signed_distance(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(gx.shape)
    return clear, np.array([x0, y0]), res


def _joined(grid, a, b, radius):
    """Whether a and b are joined through cells at least ``radius`` from every obstacle and the
    bounds: whether a disc of that radius can get from one to the other."""
    from scipy import ndimage

    clear, origin, res = grid
    lab, _ = ndimage.label(clear >= radius)
    ia, ib = (tuple(np.floor((np.asarray(p) - origin) / res).astype(int)) for p in (a, b))
    return bool(lab[ia] != 0 and lab[ia] == lab[ib])


def _narrowest_chord(world, pts, angles=36):
    """At each point, the shortest straight chord through it from obstacle to obstacle (m): the
    free width there, whatever the direction of the passage (to 0.1 %, 5 degree steps)."""
    pts = np.asarray(pts, float)
    psi = np.linspace(0.0, np.pi, angles, endpoint=False)
    u = np.repeat(np.stack([np.cos(psi), np.sin(psi)], 1)[None], len(pts), 0).reshape(-1, 2)
    origin = np.repeat(pts, angles, 0)
    width = np.zeros(len(origin))
    for s in (1.0, -1.0):  # sphere tracing along +u and -u
        dist = np.zeros(len(origin))
        for _ in range(400):
            step = world.signed_distance(origin + s * dist[:, None] * u, include_bounds=False)
            dist += np.maximum(step, 0.0)
            if np.all(step < 1e-5):
                break
        width += dist
    return width.reshape(len(pts), angles).min(axis=1)


@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_new_families_give_valid_worlds_with_a_guidance_path(family):
    env = deform_env.parallel_env(scenario=family)
    for seed in range(50):
        env.reset(seed=seed)  # places the team and plans the guidance path, or raises
        sc = env.scenario
        validate_geometry(sc)  # start and goal free and inside the bounds, goal reachable
        assert scenario_from_dict(sc.to_dict()) == sc
        assert np.all(env.obstacles.signed_distance(env.world.positions) > env.robot.radius), seed
        assert env.start_formation == "line", seed  # the 4-robot line fits at the start
        p = env.path.points
        assert np.allclose(p[-1], env.goal) and env.path.length > 8.0, seed
        assert env.obstacles.signed_distance(p).min() > env.robot.radius, seed


def test_random_funnel_neck_is_the_narrowest_free_width():
    env = deform_env.parallel_env(scenario="random_funnel")
    necks, angles = [], []
    for seed in range(50):
        env.reset(seed=seed)
        sc = env.scenario
        # the narrowest free width along the guidance path, measured on the obstacles
        s = env.path.s[env.obstacles.signed_distance(env.path.points, include_bounds=False) < 0.8]  # neck <= 1.3 m
        s0 = s[np.argmin(_narrowest_chord(env.obstacles, env.path.point_at(s), angles=18))]
        fine = env.path.point_at(np.linspace(s0 - 0.1, s0 + 0.1, 41))  # every 5 mm round the narrowest point
        neck = float(_narrowest_chord(env.obstacles, fine).min())
        assert 0.45 - 0.01 <= neck <= 1.3 + 0.01, (seed, neck)
        stated = float(re.search(r"neck ([0-9.]+) m", sc.description).group(1))
        assert neck == pytest.approx(stated, abs=0.02), seed
        # no way round it: a disc a little wider than the neck cannot get from start to goal
        grid = _clearance_grid(sc)
        assert _joined(grid, env.path.points[0], env.goal, 0.5 * neck - 0.03), seed
        assert not _joined(grid, env.path.points[0], env.goal, 0.5 * neck + 0.03), seed
        necks.append(neck)
        angles.append(sc.team.heading_deg % 90.0)
    assert min(necks) < 0.55 and max(necks) > 1.2  # the whole range is drawn
    assert 10.0 < np.median(angles) < 80.0 and np.ptp(angles) > 60.0  # any orientation, not axis-aligned


def _door_widths(sc, room, rows, cols, step=0.005):
    """The free gaps along the maze's grid lines (its doors), m."""
    world = _world(sc)
    widths = []
    lines = [("v", i * room, rows) for i in range(cols + 1)] + [("h", j * room, cols) for j in range(1, rows)]
    for o, c, n in lines:
        u = np.arange(0.0, n * room + step / 2, step)
        pts = np.stack([np.full_like(u, c), u] if o == "v" else [u, np.full_like(u, c)], 1)
        free = np.concatenate([[0], (world.signed_distance(pts, include_bounds=False) > 0).astype(int), [0]])
        ends = np.flatnonzero(np.diff(free))
        widths += [(b - a) * step for a, b in zip(ends[::2], ends[1::2])]
    return widths


@pytest.mark.parametrize("kwargs", [{}, {"min_width": 0.5, "max_door": 0.7}, {"min_width": 1.4, "room": 3.5, "rows": 2, "cols": 5}])
def test_random_maze_doors_and_route_keep_min_width(kwargs):
    from deform_env.scenarios.generated import random_maze

    full = {"min_width": 1.0, "room": 3.0, "rows": 3, "cols": 4, **kwargs}
    seeds = range(50) if not kwargs else range(10)
    narrowest = []
    for seed in seeds:
        sc = random_maze(np.random.default_rng(seed), 4, **kwargs)
        doors = _door_widths(sc, full["room"], full["rows"], full["cols"])
        assert len(doors) == full["rows"] * full["cols"] + 1, seed  # a tree of rooms, plus the two halls
        assert min(doors) >= full["min_width"] - 0.01, (seed, min(doors))
        narrowest.append(min(doors))
        # along some route the passage is min_width wide everywhere (stubs and hairpins included)
        assert _joined(_clearance_grid(sc), sc.team.start, sc.goal, 0.5 * full["min_width"] - 0.02), seed
        validate_geometry(sc)
    assert min(narrowest) < full["min_width"] + 0.1  # doors as narrow as allowed do occur


def _hairpin(sc, pts, window=6.0, leg=1.0, min_turn=150.0, ds=0.1):
    """Whether the path turns back (two tangents, ``leg`` m before and after the turn, at least
    ``min_turn`` degrees apart, within ``window`` m of path) around a wall between the two legs."""
    d = np.gradient(pts, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    walls = [(np.asarray(o.a), np.asarray(o.b)) for o in sc.obstacles if o.kind == "wall"]

    def side(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    m, k = int(leg / ds), int(window / ds)
    cmin = np.cos(np.radians(min_turn))
    for i in range(m, len(pts) - m):
        for j in range(i + 1, min(len(pts) - m, i + k)):
            if d[i] @ d[j] <= cmin and d[i - m] @ d[j + m] <= cmin:
                p, q = pts[i - m], pts[j + m]
                if any(side(p, q, a) != side(p, q, b) and side(a, b, p) != side(a, b, q) for a, b in walls):
                    return True
    return False


def test_random_maze_has_hairpins_and_stubs_in_most_draws():
    env = deform_env.parallel_env(scenario="random_maze")
    hairpins = stubs = 0
    for seed in range(50):
        env.reset(seed=seed)
        sc = env.scenario
        hairpins += _hairpin(sc, env.path.points)
        # a stub ends inside a room: its free end lies on no grid line (x, y multiples of 3 m)
        ends = np.array([p for o in sc.obstacles for p in (o.a, o.b)])
        off = np.abs(ends / 3.0 - np.round(ends / 3.0)) > 1e-6
        stubs += bool(np.any(off.all(axis=1)))
    assert hairpins >= 45, hairpins
    assert stubs >= 40, stubs


@pytest.mark.parametrize("family", NEW_FAMILIES)
def test_new_families_follow_the_seed(family):
    from deform_env.scenarios.generated import GENERATORS

    gen = GENERATORS[family]
    a = gen(np.random.default_rng(11), 4).to_dict()
    assert gen(np.random.default_rng(11), 4).to_dict() == a
    assert gen(np.random.default_rng(12), 4).to_dict()["obstacles"] != a["obstacles"]
    env1, env2 = deform_env.parallel_env(scenario=family), deform_env.parallel_env(scenario=family)
    worlds = []
    for seed in (0, 1, 2):
        env1.reset(seed=seed)
        worlds.append(env1.scenario.to_dict())
    assert worlds[0]["obstacles"] != worlds[1]["obstacles"] != worlds[2]["obstacles"]
    env2.reset(seed=1)
    assert env2.scenario.to_dict() == worlds[1]


@pytest.mark.parametrize(
    "family,kwargs,arg",
    [
        ("random_maze", {"min_width": 0.3}, "min_width"),
        ("random_maze", {"min_width": -1.0}, "min_width"),
        ("random_maze", {"max_door": 0.8}, "max_door"),
        ("random_maze", {"room": 1.0}, "room"),
        ("random_maze", {"rows": 0}, "rows"),
        ("random_maze", {"cols": 2.5}, "cols"),
        ("random_maze", {"stub_prob": 1.5}, "stub_prob"),
        ("random_funnel", {"neck": (0.3, 1.0)}, "neck"),
        ("random_funnel", {"neck": 0.5}, "neck"),
        ("random_funnel", {"neck": (1.0, 0.5)}, "neck"),
        ("random_funnel", {"neck": (0.5, 2.0)}, "gap"),
        ("random_funnel", {"mouth": (1.0, 3.0)}, "mouth"),
        ("random_funnel", {"length": (0.0, 2.0)}, "length"),
        ("random_funnel", {"width": 4.0}, "width"),
        ("random_funnel", {"obstacles": (3, 1)}, "obstacles"),
        ("random_funnel", {"before": 1.0}, "before"),
    ],
)
def test_new_families_reject_bad_arguments(family, kwargs, arg):
    from deform_env.scenarios.generated import GENERATORS

    with pytest.raises(ValueError, match=rf"^{family}: {arg} "):
        GENERATORS[family](np.random.default_rng(0), 4, **kwargs)
    env = deform_env.parallel_env(scenario=family, scenario_kwargs=kwargs)  # through the env, at reset
    with pytest.raises(ValueError, match=rf"^{family}: {arg} "):
        env.reset(seed=0)
