"""``lazy_infos=True``: the same infos as the eager build, bit for bit, read whenever."""

import copy
import hashlib
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from env_episodes import CASES, _feed, _make_env, expected, run_case
from pettingzoo.test import api_test, parallel_api_test

import deform_env
from deform_env.infos import LazyInfos


def _digest(x) -> str:
    h = hashlib.sha256()
    _feed(h, x)
    return h.hexdigest()


class _ReadsAtOnce:
    """The env with lazy infos, whose reset and step hand back ``dict(infos)``: the recorded
    digests name the container's type, and a plain dict of the built dicts must match them."""

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        return getattr(self._env, name)

    def reset(self, **kw):
        obs, infos = self._env.reset(**kw)
        assert type(infos) is LazyInfos and not infos.built
        return obs, dict(infos)

    def step(self, actions):
        *out, infos = self._env.step(actions)
        assert type(infos) is LazyInfos and not infos.built
        return (*out, dict(infos))


_RECORDED = expected(json.loads((Path(__file__).parent / "data" / "env_episodes.json").read_text()))


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_lazy_infos_give_the_recorded_episode(case):
    got = run_case(case, make_env=lambda kw: _ReadsAtOnce(_make_env({**kw, "lazy_infos": True})))
    assert got == _RECORDED[case[0]]


_LATE = ("corridor|N4|seed0|random", "random_forest|N12|seed3|fixed", "corridor|N4|seed5|fixed|noise", "random_forest|N4|seed4|fixed|per_robot|stop")


@pytest.mark.parametrize("case", [c for c in CASES if c[0] in _LATE], ids=lambda c: c[0])
def test_infos_read_after_the_episode_are_those_of_their_step(case):
    """Every step's lazy infos, first read after the episode has ended (the counters they are
    made from have moved on since), equal the eager infos of the same step."""
    _, kw, seed, _ = case
    eager, lazy = _make_env(kw), _make_env({**kw, "lazy_infos": True})
    _, want0 = eager.reset(seed=seed)
    _, got0 = lazy.reset(seed=seed)
    want, got = [want0], [got0]
    rng = np.random.default_rng(seed)
    while eager.agents:
        acts = {a: rng.uniform(-1.3, 1.3, 2).astype(np.float32) for a in eager.agents}  # some clipped
        *_, infos_e = eager.step(acts)
        *_, infos_l = lazy.step(acts)
        want.append(infos_e)
        got.append(infos_l)
    assert not lazy.agents
    assert not any(g.built for g in got)
    assert "episode" in next(iter(got[-1].values()))
    for t, (g, w) in enumerate(zip(got, want)):
        assert _digest(dict(g)) == _digest(w), f"step {t}"


def test_lazy_infos_behave_as_a_dict():
    env = deform_env.parallel_env(scenario="corridor", num_robots=4, max_cycles=6, lazy_infos=True)
    twin = deform_env.parallel_env(scenario="corridor", num_robots=4, max_cycles=6)
    env.reset(seed=2)
    twin.reset(seed=2)
    acts = {a: np.array([0.5, 0.2], np.float32) for a in env.possible_agents}

    def fresh():
        return env.step(acts)[-1], twin.step(acts)[-1]

    infos, plain = fresh()
    assert isinstance(infos, dict) and not infos.built
    assert infos == plain and plain == infos and not infos != plain
    infos, plain = fresh()
    assert len(infos) == 4 and "robot_0" in infos and list(infos) == list(plain)
    infos, plain = fresh()
    assert json.dumps(infos, sort_keys=False) == json.dumps(plain)
    infos, plain = fresh()
    back = pickle.loads(pickle.dumps(infos))
    assert type(back) is dict and back == plain
    infos, plain = fresh()
    deep = copy.deepcopy(infos)
    assert type(deep) is dict and deep == plain and deep["robot_1"] is not infos["robot_1"]
    infos, plain = fresh()  # the last step: the episode record
    assert {**infos} == plain and dict(infos) == plain and infos.copy() == plain
    assert infos["robot_3"]["episode"]["l"] == 6
    infos["robot_0"]["terminal_observation"] = 1  # what SB3's vector envs write into an info
    assert infos["robot_0"]["terminal_observation"] == 1
    assert infos.get("robot_9") is None and repr(infos) == repr({**plain, "robot_0": infos["robot_0"]})


def test_eager_infos_stay_plain_dicts():
    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    _, infos = env.reset(seed=0)
    assert type(infos) is dict and all(type(v) is dict for v in infos.values())


def test_lazy_infos_pass_the_pettingzoo_api_test():
    parallel_api_test(deform_env.parallel_env(scenario="corridor", max_cycles=60, lazy_infos=True), num_cycles=60)


def test_lazy_infos_pass_the_aec_api_test():
    api_test(deform_env.env(scenario="corridor", max_cycles=40, lazy_infos=True), num_cycles=40)


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_lazy_infos_must_be_a_bool(bad):
    with pytest.raises(ValueError, match="lazy_infos must be True or False"):
        deform_env.parallel_env(scenario="corridor", lazy_infos=bad)
