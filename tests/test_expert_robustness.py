"""The expert's robustness fixes (``RecoveryConfig`` and the d_safe switches of ``MPCConfig``; all on in ``DeformConfig.robust()``).

Each regression test runs the default expert and, where it is affordable, the same world with
the fix switched off, so the test shows that the fix is what makes the difference.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import deform_env
from deform_env.policy import Policy
from deform_env.rollout import rollout
from deform_policies.common import TeamView
from deform_policies.deform import DeformConfig, DeformPolicy
from deform_policies.deform.consensus import reference_input
from deform_policies.deform.mpc import separating_half_plane
from deform_policies.deform.policy import contact_guard
from deform_policies.deform.recovery import LocalPlanner, StallMonitor, segment_clearance
from deform_policies.deform.stages import MPCController

#: a wall from the west bound to x = 7 m: from the start south of it the guidance path turns 180 degrees around its free end
HAIRPIN = {
    "name": "hairpin",
    "description": "a wall from the west bound to x = 7; start south of it, goal north of it",
    "bounds": [[-1.0, -2.6], [10.0, 2.6]],
    "obstacles": [{"kind": "wall", "a": [-1.0, 0.0], "b": [7.0, 0.0], "thickness": 0.15}],
    "team": {"num_robots": 4, "start": [1.5, -1.3], "heading_deg": 0.0, "formation": "line"},
    "goal": [1.5, 1.3],
    "max_cycles": 1200,
}


#: a corridor that turns 90 degrees left around the corner of a thin wall
CORNER = {
    "name": "corner",
    "description": "a corridor that turns 90 degrees left around a thin wall's corner",
    "bounds": [[-3.0, -2.0], [8.0, 9.0]],
    "obstacles": [{"kind": "wall", "a": [-3.0, 1.0], "b": [4.0, 1.0], "thickness": 0.1}, {"kind": "wall", "a": [4.0, 1.0], "b": [4.0, 9.0], "thickness": 0.1}],
    "team": {"num_robots": 4, "start": [0.0, -0.5], "heading_deg": 0.0, "formation": "line"},
    "goal": [6.0, 7.5],
    "max_cycles": 1500,
}


def _episode(scenario, config: DeformConfig, seed: int = 0, max_cycles: int | None = None) -> tuple[dict, DeformPolicy]:
    pol = DeformPolicy(config)
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=4, max_cycles=max_cycles), pol, seed)
    return ep.metrics, pol


# ------------------------------------------------------------------------------ parts
def test_the_half_plane_holds_the_robot_and_separates_the_pair():
    p_i, p_j = np.array([0.0, 0.0]), np.array([0.2, 0.1])
    a_i = separating_half_plane(p_i, p_j, 0.3)
    a_j = separating_half_plane(p_j, p_i, 0.3)
    assert a_i[:2] @ p_i >= a_i[2] - 1e-12 and a_j[:2] @ p_j >= a_j[2] - 1e-12  # standing still is feasible
    # any two points on the two sides are at least min(d_safe, d) apart along the normal
    rng = np.random.default_rng(0)
    for _ in range(200):
        q_i, q_j = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        if a_i[:2] @ q_i >= a_i[2] and a_j[:2] @ q_j >= a_j[2]:
            assert np.linalg.norm(q_i - q_j) >= min(0.3, np.linalg.norm(p_i - p_j)) - 1e-9


def test_the_planner_goes_around_a_seen_wall_and_moves_a_slot_out_of_it():
    wall = np.column_stack([np.full(41, 1.0), np.linspace(-2.0, 2.0, 41)])  # x = 1, y in [-2, 2]
    planner = LocalPlanner(DeformConfig.robust().recovery)
    way, how = planner.waypoint(np.array([0.0, 0.0]), np.array([2.0, 0.0]), wall)
    assert how == "detour" and segment_clearance(np.array([0.0, 0.0]), way, wall) >= 0.13
    assert abs(way[1]) > 1.5  # towards an end of the wall
    way, how = planner.waypoint(np.array([0.0, 0.0]), np.array([-1.0, 0.5]), wall)
    assert how == "straight" and np.allclose(way, [-1.0, 0.5])
    _, how = planner.waypoint(np.array([0.0, 0.0]), np.array([1.0, 0.0]), wall)
    assert how == "moved"


def test_the_stall_monitor_needs_the_whole_window():
    mon = StallMonitor(DeformConfig.robust().recovery, 0.1)
    assert not any(mon.update(np.array([0.01 * k, 0.0])) for k in range(80))  # the first 8 s cannot be a stall
    assert mon.update(np.array([0.8, 0.0])) is False  # 0.8 m in 8 s: moving
    mon.clear()
    assert [mon.update(np.zeros(2)) for _ in range(81)][-1] is True


def test_the_default_is_the_paper_and_robust_switches_every_fix_on():
    lit = DeformConfig()
    rob = DeformConfig.robust()
    assert rob.mpc.hard_steps == 3 and rob.recovery.enabled and rob.recovery.planner and rob.selection.while_avoiding == "shrink_only"
    assert lit.mpc.hard_steps == 0 and lit.mpc.fallback == "reference" and not lit.mpc.guard_predicts and not lit.mpc.reach_both
    assert not lit.recovery.enabled and not lit.recovery.planner and not lit.recovery.consensus_attached
    assert lit.selection.while_avoiding == "frozen"
    env = deform_env.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="MPCConfig.fallback"):
        DeformPolicy(replace(DeformConfig(), mpc=replace(DeformConfig().mpc, fallback="reverse"))).reset(env.team_spec)


# ------------------------------------------------------------------------------ d_safe
class _Swap(Policy):
    """Every robot drives to the position diagonally across the team's centre, through the
    expert's controller (Eq. 7 reference, Eq. 8 MPC, contact guard): four paths through one point."""

    def __init__(self, config: DeformConfig) -> None:
        self.config = config

    def reset(self, spec, seed=None) -> None:
        self.spec = spec
        self.ctrl = MPCController(self.config)
        self.ctrl.reset(spec, seed)
        self.goals = None

    def act(self, observations):
        spec, c = self.spec, self.config
        view = TeamView.decode(spec, observations)
        if self.goals is None:
            self.goals = 2 * view.pos.mean(axis=0) - view.pos
        out = {}
        for i, agent in enumerate(view.agents):
            state = np.array([view.pos[i, 0], view.pos[i, 1], view.heading[i]])
            v_r, w_r = reference_input(state, self.goals[i], c.control.x_th, c.control.v_max, c.control.w_max)
            v, w = self.ctrl.command(i, view, state, self.goals[i], v_r, w_r, np.zeros((0, 2)))
            v, w, _ = contact_guard(spec, c.mpc.guard_margin, i, view, np.arange(len(view.agents)), np.zeros((0, 2)), v, w, c.mpc.guard_predicts)
            out[agent] = spec.action_from_command(v, w)
        return out


def _swap_min_distance(config: DeformConfig) -> float:
    scenario = {"name": "swap", "bounds": [[-5.0, -5.0], [5.0, 5.0]], "obstacles": [],
                "team": {"num_robots": 4, "start": [0.0, 0.0], "heading_deg": 45.0, "formation": "square"}, "goal": [3.0, 3.0], "max_cycles": 300}
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=4), _Swap(config), seed=0)
    return ep.metrics["min_pair_distance"]


@pytest.mark.slow
def test_a_symmetric_four_robot_swap_keeps_d_safe():
    assert _swap_min_distance(DeformConfig.robust()) >= 0.3
    lit = DeformConfig()
    assert _swap_min_distance(lit) < 0.3  # the paper's slack alone lets the pair close in


# ------------------------------------------------------------------------------ worlds
@pytest.mark.slow
def test_a_hairpin_around_a_wall_end():
    m, pol = _episode(HAIRPIN, DeformConfig.robust())
    assert m["success"] and m["collisions"] == 0, m
    assert m["min_pair_distance_settled"] >= 0.3, m
    m_off, _ = _episode(HAIRPIN, DeformConfig())
    assert not m_off["reached_goal"], "the hairpin no longer tests the fix: the paper-literal expert gets through too"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [5, 10])
def test_obstacle_rich_seeds_that_stalled_reach_the_goal(seed):
    m, pol = _episode("obstacle_rich", DeformConfig.robust(), seed)
    assert m["success"] and m["collisions"] == 0, (seed, m, pol.diagnostics)
    assert m["min_pair_distance_settled"] >= 0.3, m


@pytest.mark.slow
def test_no_robot_is_left_pinned_at_a_wall_corner():
    """A robot whose way cut the corner at its own width was pinned there, facing the wall,
    while the guard held it and the MPC kept pointing it through the wall."""
    m, pol = _episode(CORNER, DeformConfig.robust())
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    rob = DeformConfig.robust()
    off = replace(rob, recovery=replace(rob.recovery, sight=rob.recovery.clearance), mpc=replace(rob.mpc, guard_turn_away=False))
    m_off, _ = _episode(CORNER, off)
    assert not m_off["reached_goal"], "the corner no longer tests the fix"


@pytest.mark.slow
def test_a_column_standing_short_of_its_slots_at_the_goal_is_reassigned():
    """maze seed 9: the column stood at the goal, robot 3 assigned the slot beyond robot 1, and
    the progress monitor sees nothing there (the look-ahead points rest on the goal)."""
    rob = DeformConfig.robust()
    m, pol = _episode("maze", rob, seed=9)
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    m_off, _ = _episode("maze", replace(rob, recovery=replace(rob.recovery, settle_error=1e9)), seed=9)
    assert not m_off["reached_goal"], "maze seed 9 no longer tests the last-stretch stall rule"


@pytest.mark.slow
def test_two_robots_blocking_each_other_in_a_gap_break_the_deadlock():
    """maze seed 0: robot 3 pinned at a wall end's corner, robot 1 beside it in the gap."""
    rob = DeformConfig.robust()
    m, pol = _episode("maze", rob, seed=0)
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    m_off, _ = _episode("maze", replace(rob, recovery=replace(rob.recovery, yield_s=0.0)), seed=0)
    assert not m_off["reached_goal"], "maze seed 0 no longer tests the deadlock rule"
