"""PettingZoo, Gymnasium and stable-baselines3 conformance of the env and its views."""

import gymnasium
import numpy as np
import pettingzoo
import pytest
from frame_checks import assert_robots_drawn
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, render_test
from pettingzoo.test.state_test import state_test
from pettingzoo.utils import parallel_to_aec

import deform_env
from deform_env import formation_v0


def test_parallel_api():
    parallel_api_test(deform_env.parallel_env(scenario="corridor", max_cycles=300), num_cycles=300)


def test_parallel_api_generated():
    parallel_api_test(deform_env.parallel_env(scenario="random_forest", max_cycles=200), num_cycles=200)


def test_aec_api():
    api_test(parallel_to_aec(deform_env.parallel_env(scenario="corridor", max_cycles=200)), num_cycles=200)


def test_render():
    render_test(lambda render_mode=None: formation_v0.env(scenario="open", render_mode=render_mode, max_cycles=50))


def test_max_cycles():
    max_cycles_test(formation_v0)


def test_state():
    state_test(formation_v0.env(scenario="corridor", max_cycles=50), formation_v0.parallel_env(scenario="corridor"))


def test_user_snippet_runs_to_the_end_and_renders():
    env = deform_env.parallel_env(scenario="corridor", num_robots=4, render_mode="rgb_array", max_cycles=120)
    obs, infos = env.reset(seed=0)
    steps = 0
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        steps += 1
    assert steps == 120
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert_robots_drawn(frame, env.renderer, env.world.positions, env.robot.radius)  # the team, where it ended
    assert "episode" in infos["robot_0"]


def test_spaces_are_cached_and_finite():
    env = deform_env.parallel_env(scenario="corridor")
    a = env.possible_agents[0]
    assert env.observation_space(a) is env.observation_space(a)
    assert env.action_space(a) is env.action_space(a)
    assert np.all(np.isfinite(env.observation_space(a).low)) and np.all(np.isfinite(env.observation_space(a).high))
    assert env.observation_space(a).dtype == np.float32


@pytest.mark.parametrize("name", ["Corridor", "ObstacleRich", "RandomCorridor"])
def test_pettingzoo_registry(name):
    env = pettingzoo.make("parallel", f"deform/{name}-v0", max_cycles=10)
    obs, _ = env.reset(seed=1)
    assert set(obs) == set(env.possible_agents)
    aec = pettingzoo.make("aec", f"deform/{name}-v0", max_cycles=10)
    aec.reset(seed=1)
    assert aec.agent_selection == "robot_0"


def test_gymnasium_joint_view_checks():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make("deform_env/Corridor-v0", max_cycles=100)
    n = env.unwrapped.team.num_robots
    assert env.action_space == gymnasium.spaces.Box(-1, 1, (2 * n,), np.float32)
    check_env(env.unwrapped)
    sb3_check_env(gymnasium.make("deform_env/Corridor-v0", max_cycles=100).unwrapped)
    obs, _ = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape
    obs2, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and "agents" in info
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def test_all_gym_ids_registered():
    for _name, (pz_id, gym_id) in deform_env.registered_ids().items():
        assert gym_id in gymnasium.registry
        assert pz_id in pettingzoo.parallel_registry


def test_the_aec_env_checks_each_action_when_it_is_given():
    """PettingZoo's AEC conversion keeps actions until the last agent acts: a bad one must
    still raise at its own agent's step, naming it, and leave the env usable."""
    import numpy as np
    import pytest

    from deform_env import formation_v0

    env = formation_v0.env(scenario="corridor")
    env.reset(seed=0)
    first = env.agent_selection
    for bad, match in ((np.array([np.nan, 0.0]), "NaN"), (np.zeros(3), r"shape \(2,\)"), ("fast", "not numeric")):
        with pytest.raises(ValueError, match=f"'{first}'.*{match}|{match}.*'{first}'"):
            env.step(bad)
        assert env.agent_selection == first
    for _ in range(3 * len(env.possible_agents)):
        env.step(np.zeros(2, np.float32))
    assert env.agent_selection == first and not any(env.terminations.values())


def test_reset_refuses_options_that_are_not_a_dict_and_step_before_reset_says_so():
    import pytest

    env = deform_env.parallel_env(scenario="corridor")
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step({})
    with pytest.raises(ValueError, match="must be a dict"):
        env.reset(seed=0, options="x")
    obs, _ = env.reset(seed=0, options={"ignored": 1})
    assert len(obs) == env.num_agents
