"""The expert's robustness fixes (``RecoveryConfig`` and the d_safe switches of ``MPCConfig``; all on
by default, off in ``DeformConfig.paper_literal()``).

Each regression test runs the default expert and, where it is affordable, the same world with
the fix switched off, so the test shows that the fix is what makes the difference.
"""

from __future__ import annotations

from collections import deque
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


#: the team starts abreast facing north with a thin wall between robots 2 and 3 and its goal to
#: the west: when the formation turns west, robot 3's slot lies behind the wall (its free end is
#: 1 m south of the robot)
SLOT_BEHIND_WALL = {
    "name": "slot_behind_wall",
    "description": "robot 3's slot lies behind a thin wall once the team turns west",
    "bounds": [[-7.0, -3.0], [3.0, 4.0]],
    "obstacles": [{"kind": "wall", "a": [0.45, -1.0], "b": [0.45, 4.0], "thickness": 0.05}],
    "team": {"num_robots": 4, "start": [0.0, 0.0], "heading_deg": 90.0, "formation": "line"},
    "goal": [-5.5, 0.0],
    "max_cycles": 1200,
}


def _episode(scenario, config: DeformConfig, seed: int = 0, max_cycles: int | None = None) -> tuple[dict, DeformPolicy]:
    pol = DeformPolicy(config)
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=4, max_cycles=max_cycles), pol, seed)
    return ep.metrics, pol


#: a run with a fix switched off is checked not to have arrived by this many times the time the
#: run with the fix needed (each of them, when traced, stood until its time limit), not run to the
#: limit: the fix is then what makes the difference, at a fraction of the cost
OFF_FACTOR = 1.25


def _cycles_for(m: dict, factor: float = OFF_FACTOR) -> int:
    """Control steps for ``factor`` times the time of the episode whose metrics are ``m``."""
    return int(round(factor * m["time"] / 0.1))


class _Stood:
    """A hook that ends the rollout once the team stands: no robot has moved more than ``eps``
    (m) over the last ``window_s`` (s) of 0.1 s steps."""

    def __init__(self, window_s: float = 20.0, eps: float = 0.2) -> None:
        self.eps, self.seen = eps, deque(maxlen=int(round(window_s / 0.1)) + 1)

    def on_step(self, env, step) -> bool:
        self.seen.append(env.pose[0][:, :2].copy())
        return len(self.seen) == self.seen.maxlen and float(np.linalg.norm(self.seen[-1] - self.seen[0], axis=1).max()) < self.eps


class _AllNorthOf:
    """A hook that keeps the time (s) at which every robot's centre is first north of ``y`` (m),
    and with ``stop`` ends the rollout then."""

    def __init__(self, y: float, stop: bool = True) -> None:
        self.y, self.stop, self.steps, self.at = y, stop, 0, None

    def on_step(self, env, step) -> bool:
        self.steps += 1
        if self.at is None and bool((env.pose[0][:, 1] > self.y).all()):
            self.at = round(self.steps * 0.1, 6)
        return self.stop and self.at is not None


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
    planner = LocalPlanner(DeformConfig().recovery)
    way, how = planner.waypoint(np.array([0.0, 0.0]), np.array([2.0, 0.0]), wall)
    assert how == "detour" and segment_clearance(np.array([0.0, 0.0]), way, wall) >= 0.13
    assert abs(way[1]) > 1.5  # towards an end of the wall
    way, how = planner.waypoint(np.array([0.0, 0.0]), np.array([-1.0, 0.5]), wall)
    assert how == "straight" and np.allclose(way, [-1.0, 0.5])
    _, how = planner.waypoint(np.array([0.0, 0.0]), np.array([1.0, 0.0]), wall)
    assert how == "moved"


def test_the_stall_monitor_needs_the_whole_window():
    mon = StallMonitor(DeformConfig().recovery, 0.1)
    assert not any(mon.update(np.array([0.01 * k, 0.0])) for k in range(80))  # the first 8 s cannot be a stall
    assert mon.update(np.array([0.8, 0.0])) is False  # 0.8 m in 8 s: moving
    mon.clear()
    assert [mon.update(np.zeros(2)) for _ in range(81)][-1] is True


def test_every_fix_is_on_by_default_and_off_in_the_literal_profile():
    lit = DeformConfig.paper_literal()
    rob = DeformConfig()
    assert rob.mpc.hard_steps == 3 and rob.recovery.enabled and rob.recovery.planner and rob.selection.while_avoiding == "shrink_only"
    assert lit.mpc.hard_steps == 0 and lit.mpc.fallback == "reference" and not lit.mpc.guard_predicts and not lit.mpc.reach_predicts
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


class _PairBelow:
    """A hook that ends the rollout once two robots' centres are closer than ``limit`` (m),
    keeping the least centre distance seen."""

    def __init__(self, limit: float) -> None:
        self.limit, self.least = limit, np.inf

    def on_step(self, env, step) -> bool:
        p = env.pose[0]
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(len(p), 1)]
        self.least = min(self.least, float(d.min()))
        return self.least < self.limit


def _swap_min_distance(config: DeformConfig, stop_below: float | None = None) -> float:
    """The least centre distance of the swap; with ``stop_below`` (m) the episode ends once it
    is below that (the run only has to show that it gets there)."""
    scenario = {
        "name": "swap",
        "bounds": [[-5.0, -5.0], [5.0, 5.0]],
        "obstacles": [],
        "team": {"num_robots": 4, "start": [0.0, 0.0], "heading_deg": 45.0, "formation": "square"},
        "goal": [3.0, 3.0],
        "max_cycles": 300,
    }
    watch = _PairBelow(stop_below if stop_below is not None else -1.0)
    ep = rollout(deform_env.parallel_env(scenario=scenario, num_robots=4), _Swap(config), seed=0, hooks=[watch])
    return ep.metrics["min_pair_distance"] if ep.ended else watch.least


@pytest.mark.slow
def test_a_symmetric_four_robot_swap_keeps_d_safe():
    assert _swap_min_distance(DeformConfig()) >= 0.3
    lit = DeformConfig.paper_literal()
    assert _swap_min_distance(lit, stop_below=0.3) < 0.3  # the paper's slack alone lets the pair close in


# ------------------------------------------------------------------------------ worlds
@pytest.mark.slow
def test_a_hairpin_around_a_wall_end():
    north = _AllNorthOf(0.2, stop=False)
    m = rollout(deform_env.parallel_env(scenario=HAIRPIN, num_robots=4), DeformPolicy(DeformConfig()), 0, hooks=[north]).metrics
    assert m["success"] and m["collisions"] == 0, m
    assert m["min_pair_distance_settled"] >= 0.3, m
    # the fixes bring every robot round the wall's end (north of it); traced to its 89 s end,
    # the paper-literal run leaves robot 2 south of the wall: it is checked at OFF_FACTOR times
    # the time the fixed run needed to bring them all round
    assert north.at is not None
    north_off = _AllNorthOf(0.2)
    ep_off = rollout(deform_env.parallel_env(scenario=HAIRPIN, num_robots=4, max_cycles=_cycles_for({"time": north.at})), DeformPolicy(DeformConfig.paper_literal()), 0, hooks=[north_off])
    assert north_off.at is None and not ep_off.metrics["reached_goal"], f"the hairpin no longer tests the fix: the paper-literal expert brings every robot round the wall's end too ({north_off.at} s)"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [5, 10])
def test_obstacle_rich_seeds_that_stalled_reach_the_goal(seed):
    m, pol = _episode("obstacle_rich", DeformConfig(), seed)
    assert m["success"] and m["collisions"] == 0, (seed, m, pol.diagnostics)
    assert m["min_pair_distance_settled"] >= 0.3, m


@pytest.mark.slow
def test_obstacle_rich_seed_10_stalls_under_the_old_minimiser_unless_the_fixes_are_on():
    """Seed 10 stalled in the versions before 0.3, whose Eq. 2 / Eq. 4 minimiser was L-BFGS-B;
    since the compiled Gauss-Newton minimiser the literal profile gets through too, so the
    stall is recreated with the old minimiser (``GoalConfig.solver="lbfgsb"``): the fixes get
    the team through, the paper's method as written does not.  (Seed 5's stall does not come
    back with the old minimiser; the test above keeps it as a plain check, and its fix is tested
    by ``test_deform_stages.py::test_the_formation_heading_does_not_flip_with_the_leader``.)"""
    def old(c: DeformConfig) -> DeformConfig:
        return replace(c, goals=replace(c.goals, solver="lbfgsb"))

    m, pol = _episode("obstacle_rich", old(DeformConfig()), 10)
    assert m["success"] and m["collisions"] == 0 and m["min_pair_distance_settled"] >= 0.3, (m, pol.diagnostics)
    # the literal profile, for OFF_FACTOR times the time the fixes needed, or until the team
    # stands (traced, it stood from 40 s until the 400 s limit)
    stood = _Stood()
    ep_off = rollout(deform_env.parallel_env(scenario="obstacle_rich", num_robots=4, max_cycles=_cycles_for(m)), DeformPolicy(old(DeformConfig.paper_literal())), 10, hooks=[stood])
    assert not ep_off.ended or not ep_off.metrics["reached_goal"], f"seed 10 no longer tests the fixes: the literal profile gets through with the old minimiser too ({ep_off.metrics['time']} s)"


def test_the_minimisers_of_eq_2_and_4_move_away_from_a_wall_and_a_bad_one_is_named():
    from deform_policies.deform.goals import SOLVERS, avoidance_goal, refine_local_goal

    wall = np.stack([np.full(21, 1.0), np.linspace(-1.0, 1.0, 21)], axis=1)  # points on x = 1
    for solver in SOLVERS:
        g = refine_local_goal(np.array([0.5, 0.0]), wall, solver=solver)
        assert g[0] < 0.5 and abs(g[1]) < 1e-6, (solver, g)
        assert avoidance_goal(np.array([0.9, 0.0]), wall, solver=solver)[0] < 0.9
    with pytest.raises(ValueError, match="GoalConfig.solver"):
        refine_local_goal(np.array([0.5, 0.0]), wall, solver="newton")
    env = deform_env.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="GoalConfig.solver"):
        DeformPolicy(replace(DeformConfig(), goals=replace(DeformConfig().goals, solver="newton"))).reset(env.team_spec)


@pytest.mark.slow
def test_no_robot_is_left_pinned_at_a_wall_corner():
    """A robot whose way cut the corner at its own width was pinned there, facing the wall,
    while the guard held it and the MPC kept pointing it through the wall."""
    m, pol = _episode(CORNER, DeformConfig())
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    # Traced at 0.3.0, where the run with the sight clearance and guard_turn_away off was
    # truncated; since 0.4.0 (the reach that predicts neighbours, stable solver slots) the
    # team no longer comes to that corner so, and the run without them succeeds too (measured:
    # 58.0 s either way), so only the positive half is left.


@pytest.mark.slow
def test_a_column_standing_short_of_its_slots_at_the_goal_is_reassigned():
    """maze seed 9: the column stood at the goal, robot 3 assigned the slot beyond robot 1, and
    the progress monitor sees nothing there (the look-ahead points rest on the goal)."""
    rob = DeformConfig()
    m, pol = _episode("maze", rob, seed=9)
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    # Traced at 0.3.0, where the run without the rule was truncated; since 0.4.0 the column no
    # longer stands there, with theta* from the centroid or from the leader (measured: 33.7 s
    # with and without the rule), so only the positive half is left.


@pytest.mark.slow
def test_two_robots_blocking_each_other_in_a_gap_break_the_deadlock():
    """maze seed 0: robot 3 pinned at a wall end's corner, robot 1 beside it in the gap."""
    rob = DeformConfig()
    m, pol = _episode("maze", rob, seed=0)
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    # With theta* from the leader (the paper's rule, as when the deadlock was traced) the two
    # robots still block each other there: the rule gets them through, and without it the run
    # is truncated (measured at 0.4.0: 32.8 s against the 250 s limit).
    lead = replace(rob, width=replace(rob.width, heading_from="leader"))
    m_lead, pol_lead = _episode("maze", lead, seed=0)
    assert m_lead["success"], m_lead
    assert pol_lead.diagnostics["yields"] >= 1, pol_lead.diagnostics  # the rule is what ran there
    # Traced with NumPy's AVX-512 loops, where the run without the rule was truncated. With its
    # AVX2 loops (some results differ in the last bit) that run got through this world too
    # (31.9 s on Haswell/AVX2), and at d37cff6 it does with the AVX-512 loops as well (29.8 s
    # on Haswell/AVX-512, 2026-12-25), so only the positive half is left: the rule fires and
    # the team arrives.


class _Until:
    """A hook that ends the rollout once ``done()`` is true."""

    def __init__(self, done) -> None:
        self.done = done

    def on_step(self, env, step) -> bool:
        return bool(self.done())


@pytest.mark.slow
def test_a_follower_whose_slot_lies_behind_a_wall_goes_round_it():
    """When the team turns west, robot 3's slot lies behind the wall beside it: the planner's way
    takes it round the wall's free end; without the planner the stall recovery has to step in;
    with neither it drives at the wall until the time limit."""
    rob = DeformConfig()
    m, pol = _episode(SLOT_BEHIND_WALL, rob)
    assert m["success"] and m["collisions"] == 0, (m, pol.diagnostics)
    assert pol.diagnostics["detour_steps"] > 0 and pol.diagnostics["recovery_entries"] == 0, pol.diagnostics
    # without the planner: ended as soon as the stall recovery steps in (else run to its end)
    pol_np = DeformPolicy(replace(rob, recovery=replace(rob.recovery, planner=False)))
    ep_np = rollout(deform_env.parallel_env(scenario=SLOT_BEHIND_WALL, num_robots=4), pol_np, 0, hooks=[_Until(lambda: pol_np.diagnostics["recovery_entries"] >= 1)])
    assert not ep_np.ended or not ep_np.metrics["reached_goal"], "the wall no longer blocks robot 3's straight line"
    m_off, _ = _episode(SLOT_BEHIND_WALL, replace(rob, recovery=replace(rob.recovery, planner=False, enabled=False)), max_cycles=_cycles_for(m))
    assert not m_off["reached_goal"], f"the slot behind the wall no longer tests the planner ({m_off['time']} s)"


# ------------------------------------------------------------------------------ the MPC's neighbours
def _view(pos, heading, speed) -> TeamView:
    n = len(pos)
    return TeamView(
        [f"robot_{i}" for i in range(n)], np.asarray(pos, float), np.asarray(heading, float), np.column_stack([speed, np.zeros(n)]), np.zeros((n, 2)), np.zeros(2), np.zeros((n, 0)), np.zeros((n, 0))
    )


def test_the_neighbour_bound_keeps_an_approaching_robot_and_drops_a_receding_one():
    env = deform_env.parallel_env(num_robots=3)
    env.reset(seed=0)
    ctl = MPCController(DeformConfig())
    ctl.reset(env.team_spec)
    # robot 1 is 1.6 m east, beyond the static reach (0.22 * 4 + 0.3 = 1.18 m), driving west at 0.22 m/s;
    # robot 2 is 1.0 m north, inside the static reach, driving north (away) at 0.22 m/s
    view = _view([[0.0, 0.0], [1.6, 0.0], [0.0, 1.0]], [0.0, np.pi, np.pi / 2], [0.0, 0.22, 0.22])
    assert ctl.neighbours(0, view) == [1]
    static = MPCController(DeformConfig.paper_literal())
    static.reset(env.team_spec)
    assert static.neighbours(0, view) == [2]


def _robot0_input(c: DeformConfig, view: TeamView, sel: list[int]) -> np.ndarray:
    """Robot 0's first MPC input with the teammates ``sel`` as its neighbours (tight tolerance)."""
    from deform_policies.deform.mpc import UnicycleMPC

    pos = view.pos
    vj = view.vel[sel, 0]
    nb = np.column_stack([pos[sel], vj * np.cos(view.heading[sel]), vj * np.sin(view.heading[sel])])
    planes = np.array([separating_half_plane(pos[0], pos[j], c.mpc.d_safe, c.mpc.hard_margin) for j in sel]) if sel else None
    goal = -0.5 * pos[0]  # ahead of the robot, give or take 0.2 rad: one local optimum
    th = float(np.arctan2(*(goal - pos[0])[::-1])) + 0.2
    sol = UnicycleMPC(replace(c.mpc, tol=1e-8), len(sel)).solve(np.r_[pos[0], th], np.r_[goal, th], np.array([0.22, 0.0]), nb, planes)
    assert sol.ok
    return sol.u[0]


def test_the_rows_left_out_do_not_change_the_solution():
    """Robot 0's MPC with every teammate against the one with only those that can bind."""
    c = DeformConfig()
    env = deform_env.parallel_env(num_robots=6)
    env.reset(seed=0)
    ctl = MPCController(c)
    ctl.reset(env.team_spec)
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(12):
        pos = rng.uniform(-2.0, 2.0, (6, 2))
        if min(np.linalg.norm(pos[i] - pos[j]) for i in range(6) for j in range(i)) < 0.35:
            continue
        view = _view(pos, rng.uniform(-np.pi, np.pi, 6), rng.uniform(0.0, 0.22, 6))
        near = ctl.neighbours(0, view)
        every = [int(j) for j in np.argsort(np.linalg.norm(pos - pos[0], axis=1)) if j != 0]
        assert np.allclose(_robot0_input(c, view, near), _robot0_input(c, view, every), atol=1e-4)
        compared += len(near) < len(every)
    assert compared >= 3  # some cases do leave rows out
