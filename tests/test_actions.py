"""Bad actions raise a ValueError naming the agent, before any state changes."""

import numpy as np
import pytest

import deform_env


@pytest.fixture
def env():
    e = deform_env.parallel_env(scenario="corridor")
    e.reset(seed=0)
    return e


def _good(env):
    return {a: np.zeros(2, np.float32) for a in env.agents}


@pytest.mark.parametrize(
    "agent,value,msg",
    [
        ("robot_2", np.array([np.nan, 0.0]), "robot_2.*NaN"),
        ("robot_1", np.array([0.0, np.inf]), "robot_1.*NaN or inf"),
        ("robot_3", np.zeros(3), "robot_3.*shape"),
        ("robot_0", "fast", "robot_0.*not numeric"),
        ("robot_1", [1 + 2j, 0.0], "robot_1.*not numeric"),  # a list of complex numbers (a review's case)
    ],
)
def test_bad_values(env, agent, value, msg):
    before = env.world.positions.copy(), env.steps
    acts = _good(env)
    acts[agent] = value
    with pytest.raises(ValueError, match=msg):
        env.step(acts)
    assert np.array_equal(env.world.positions, before[0]) and env.steps == before[1]
    env.step(_good(env))  # still usable
    assert env.steps == 1


def test_unknown_and_missing_agents(env):
    acts = _good(env)
    acts["robot_9"] = np.zeros(2)
    with pytest.raises(ValueError, match="robot_9"):
        env.step(acts)
    acts = _good(env)
    del acts["robot_1"]
    with pytest.raises(ValueError, match="robot_1"):
        env.step(acts)
    with pytest.raises(ValueError, match="dict"):
        env.step([0, 0])
    assert env.steps == 0


def test_out_of_range_is_clipped_and_counted(env):
    acts = _good(env)
    acts["robot_0"] = np.array([3.0, -2.0])
    _, _, _, _, infos = env.step(acts)
    assert infos["robot_0"]["action_clipped"] == 2
    assert infos["robot_1"]["action_clipped"] == 0
    _, _, _, _, infos = env.step(acts)
    assert infos["robot_0"]["action_clipped_total"] == 4


def test_action_mapping(env):
    spec = env.team_spec
    a = spec.action_from_command(0.11, -0.75)
    assert np.allclose(a, [0.0, -0.5])
    v, w = spec.command_from_action(np.array([1.0, 1.0]))
    assert v == pytest.approx(0.22) and w == pytest.approx(1.5)


def test_step_after_the_end_says_reset():
    e = deform_env.parallel_env(scenario="open", max_cycles=2)
    e.reset(seed=0)
    e.step({a: np.zeros(2) for a in e.agents})
    e.step({a: np.zeros(2) for a in e.agents})
    with pytest.raises(RuntimeError, match="reset"):
        e.step({})
