"""The scenario file format: what loads, and every error naming its field."""

import copy
import json

import numpy as np
import pytest

import deform_env
from deform_env.scenarios import SCENARIO_NAMES, ScenarioError, load_scenario_file, scenario_from_dict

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


def test_good_file_loads_in_every_format(tmp_path):
    p = tmp_path / "w.json"
    p.write_text(json.dumps(GOOD))
    sc = load_scenario_file(p)
    assert sc.name == "my_world" and len(sc.obstacles) == 3 and sc.team.num_robots == 3
    yaml = pytest.importorskip("yaml")
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(GOOD))
    assert load_scenario_file(tmp_path / "w.yaml") == sc
    toml = (
        'name = "my_world"\nbounds = [[-2.0, -3.0], [12.0, 3.0]]\ngoal = [10.5, 0.0]\n'
        "[team]\nnum_robots = 3\nstart = [0.0, 0.0]\nheading_deg = 0.0\nformation = \"line\"\n"
        '[[obstacles]]\nkind = "wall"\na = [2.0, 1.5]\nb = [9.0, 1.5]\nthickness = 0.15\n'
        '[[obstacles]]\nkind = "box"\ncenter = [5.0, -1.8]\nsize = [1.0, 1.0]\nyaw_deg = 10.0\n'
        '[[obstacles]]\nkind = "cylinder"\ncenter = [7.0, -0.5]\nradius = 0.3\n'
    )
    (tmp_path / "w.toml").write_text(toml)
    assert load_scenario_file(tmp_path / "w.toml") == sc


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
    with pytest.raises(ScenarioError, match="team.formation"):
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
