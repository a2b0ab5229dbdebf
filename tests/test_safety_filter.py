"""The safety layer (``deform_policies.safety.SafetyFilter``, registry ``safe:KEY``)."""

from __future__ import annotations

import numpy as np
import pytest

import deform_env
from deform_env.registry import make_policy
from deform_env.rollout import RecordActions, rollout
from deform_policies.safety import SafetyFilter

#: four robots on a 1.6 m square, each driven at full speed towards the opposite corner
SWAP = {"name": "swap", "bounds": [[-4.0, -4.0], [4.0, 4.0]], "obstacles": [],
        "team": {"num_robots": 4, "start": [0.0, 0.0], "heading_deg": 45.0, "formation": "square"}, "goal": [3.0, 3.0], "max_cycles": 250}


class _HeadOn:
    """Each robot drives at its opposite corner, with a random turn jitter (seeded)."""

    def reset(self, spec, seed=None):
        self.spec, self.goals = spec, None
        self.rng = np.random.default_rng(seed)

    def act(self, observations):
        from deform_policies.common import TeamView

        view = TeamView.decode(self.spec, observations)
        if self.goals is None:
            self.goals = 2 * view.pos.mean(axis=0) - view.pos
        out = {}
        for i, a in enumerate(view.agents):
            d = self.goals[i] - view.pos[i]
            err = np.arctan2(d[1], d[0]) - view.heading[i]
            err = (err + np.pi) % (2 * np.pi) - np.pi
            w = np.clip(2 * err + self.rng.normal(0, 0.3), -self.spec.w_max, self.spec.w_max)
            out[a] = self.spec.action_from_command(self.spec.v_max if abs(err) < 1.0 else 0.0, w)
        return out


def _min_pair(policy, scenario=SWAP, seed=0) -> float:
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=4), policy, seed)
    return ep.metrics["min_pair_distance"], ep.metrics


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_filter_keeps_d_safe_on_a_head_on_swap(seed):
    raw, _ = _min_pair(_HeadOn(), seed=seed)
    assert raw < 0.3  # the swap does test something
    safe, m = _min_pair(SafetyFilter(_HeadOn()), seed=seed)
    assert safe >= 0.3 and m["collisions"] == 0, (safe, m)


@pytest.mark.parametrize("seed", [0, 1])
def test_random_actions_behind_the_filter_keep_d_safe_and_touch_nothing(seed):
    for scenario in ("obstacle_rich", "corridor"):
        env = deform_env.parallel_env(scenario=scenario, num_robots=4, max_cycles=300)
        ep = rollout(env, make_policy("safe:random"), seed)
        assert ep.metrics["min_pair_distance_settled"] >= 0.3 and ep.metrics["collisions"] == 0, (scenario, ep.metrics)


def test_a_safe_action_passes_unchanged_bit_for_bit():
    """Far from everything (open space, robots 1 m apart), the filter is the identity."""
    sc = {"name": "far", "bounds": [[-10.0, -10.0], [10.0, 10.0]], "obstacles": [],
          "team": {"num_robots": 2, "start": [0.0, 0.0], "heading_deg": 90.0, "formation": "line"}, "goal": [0.0, 8.0], "max_cycles": 30}
    rec_raw, rec_safe = RecordActions(), RecordActions()
    rollout(deform_env.parallel_env(scenario=sc, num_robots=2), make_policy("path-follower"), 0, hooks=[rec_raw])
    pol = make_policy("safe:path-follower")
    rollout(deform_env.parallel_env(scenario=sc, num_robots=2), pol, 0, hooks=[rec_safe])
    assert np.stack(rec_raw.actions).tobytes() == np.stack(rec_safe.actions).tobytes()
    assert pol.diagnostics["filtered"] == 0


def test_the_registry_key_and_its_errors():
    pol = make_policy("safe:pretrained:corridor")
    assert isinstance(pol, SafetyFilter) and type(pol.policy).__name__ == "EnsemblePolicy"
    with pytest.raises(ValueError, match="safe:KEY needs"):
        make_policy("safe:")
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        make_policy("safe:nope")


def test_the_team_at_once_constraints_are_the_per_robot_ones():
    """act() computes the obstacle points and the constraints of the whole team in one batch
    (the points only within reach); every robot's are the per-robot computation's, bit for bit."""
    from deform_policies.common import TeamView

    near_obstacles = 0
    for scenario, key in (("maze", "safe:random"), ("obstacle_rich", "safe:path-follower")):
        env = deform_env.parallel_env(scenario=scenario)
        obs, _ = env.reset(seed=3)
        pol = make_policy(key)
        pol.reset(env.team_spec, seed=3)
        checked = 0
        for _ in range(60):
            act = pol.act(obs)
            view = TeamView.decode(env.team_spec, obs)  # not the view act() cached: constraints(i, view) computes robot i alone
            batched, points = pol.team_constraints(view), pol.team_obstacle_points(view)
            near_obstacles += sum(len(p) for p in points)
            for i, (a, s) in enumerate(batched):
                a1, s1 = pol.constraints(i, view)
                assert np.array_equal(a, a1) and np.array_equal(s, s1), (scenario, i)
                alone = pol.obstacle_points(i, view)
                assert np.array_equal(points[i], alone[np.hypot(*(alone - view.pos[i]).T) < pol.config.reach + 1e-6]), (scenario, i)
                checked += len(s)
            obs, *_ = env.step(act)
        assert checked > 0
    assert near_obstacles > 0  # the maze's walls are within reach: ray constraints were compared too


def test_a_filter_without_a_policy_filters_the_actions_it_is_handed():
    """``SafetyFilter(None).filter_actions`` gives what the wrapping filter's ``act`` gives for
    the same actions (the DAgger rounds of ``--safe-rounds`` filter the learner this way)."""
    env = deform_env.parallel_env(scenario=SWAP, num_robots=4)
    obs, _ = env.reset(seed=0)
    driver, wrapped, bare = _HeadOn(), SafetyFilter(_HeadOn()), SafetyFilter(None)
    for p in (driver, wrapped, bare):
        p.reset(env.team_spec, 0)
    changed = 0
    for _ in range(60):
        asked = driver.act(obs)
        a, b = wrapped.act(obs), bare.filter_actions(obs, asked)
        assert all(np.array_equal(a[k], b[k]) for k in a)
        changed += any(not np.array_equal(b[k], asked[k]) for k in b)
        obs, *_ = env.step(b)
    assert changed > 0, "the swap makes the filter act"
    with pytest.raises(RuntimeError, match="filter_actions"):
        bare.act(obs)
