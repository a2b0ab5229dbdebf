"""The DEFORM expert's stages, one by one."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import deform_env
from deform_env.scenarios import paper_world
from deform_policies.common import ObstacleMemory, TeamView, ray_points
from deform_policies.deform.assignment import assign_slots, leader_of
from deform_policies.deform.config import DeformConfig, MPCConfig
from deform_policies.deform.consensus import consensus_reference, formation_bias, reference_input
from deform_policies.deform.goals import avoidance_goal, refine_local_goal
from deform_policies.deform.mpc import UnicycleMPC
from deform_policies.deform.selection import FormationSelector, NarrowTrail
from deform_policies.deform.stages import centroid_heading
from deform_policies.deform.width import find_max_feasible_width, width_check, width_check_casadi


def _corridor_view(x: float):
    """A 2-robot column in the paper's corridor, leader at (x, -0.25) facing +x."""
    sc = {
        "name": "probe",
        "bounds": [[-6, -7], [15, 6.5]],
        "obstacles": paper_world("corrider.world"),
        "team": {"num_robots": 2, "start": [x - 0.4, -0.25], "heading_deg": 0.0, "formation": "column"},
        "goal": [11.6, -0.27],
    }
    env = deform_env.parallel_env(scenario=sc)
    obs, _ = env.reset(seed=0)
    spec = env.team_spec
    view = TeamView.decode(spec, obs)
    mem = ObstacleMemory()
    mem.add(ray_points(view.pos, view.heading, view.depth, spec.depth_offsets, spec.depth.range_max), 0.0)
    return env, view, mem


def _true_width(env, x: float) -> float:
    ys = np.linspace(-3, 3, 6001)
    free = env.obstacles.signed_distance(np.column_stack([np.full_like(ys, x), ys]), include_bounds=False) > 0
    c = int(np.argmin(np.abs(ys + 0.25)))
    lo, hi = c, c
    while free[lo - 1]:
        lo -= 1
    while free[hi + 1]:
        hi += 1
    return float(ys[hi] - ys[lo])


@pytest.mark.parametrize("x", [4.0, 6.0, 7.5])
def test_width_check_matches_the_corridor(x):
    env, view, mem = _corridor_view(x)
    lead = int(np.argmax(view.pos[:, 0]))
    p_c = view.pos[lead]
    p_g = p_c + np.array([1.3, 0.0])
    res = width_check(p_c, p_g, mem.points(), region_width=6.0, cap=3.0)
    # the funnel narrows, so the binding width is at the far end of the region; the walls are
    # slanted by ~9 degrees, so the width across the middle line is the vertical one x cos(9 deg)
    expected = _true_width(env, p_c[0] + 1.3) * np.cos(np.radians(9.0))
    assert res.width == pytest.approx(expected, abs=0.05)
    assert abs(res.shifted_goal[1] - (-0.25)) < 0.1  # the middle of the free band


def test_closed_form_equals_the_casadi_problem():
    rng = np.random.default_rng(1)
    for _ in range(5):
        pts = rng.uniform([-0.5, -2.0], [2.0, 2.0], (40, 2))
        p_c, p_g = np.zeros(2), np.array([1.3, 0.2])
        closed = width_check(p_c, p_g, pts, 3.0, 1.5).width
        assert width_check_casadi(p_c, p_g, pts, 3.0, 1.5) == pytest.approx(closed, abs=1e-5)
    assert width_check(np.zeros(2), np.array([1.0, 0.0]), np.zeros((0, 2)), 3.0, 1.5).width == 3.0


def test_algorithm_1_shifts_towards_the_free_side():
    pts = np.column_stack([np.linspace(0, 2, 21), np.full(21, 0.5)])  # a wall 0.5 m to the left
    det = find_max_feasible_width(np.zeros(2), np.array([1.3, 0.0]), pts, 3.0, 1.5, 3, 0.05, np.radians(30))
    assert det.shifted_goal[1] < 0  # moved right, away from the wall
    assert det.width >= 2.0 - 1e-9 and 1 <= det.iterations <= 3  # never worse than the unshifted 0.5 + 1.5


def test_potential_goals_move_away_from_obstacles_and_stay_put_otherwise():
    wall = np.column_stack([np.linspace(-1, 1, 41), np.full(41, 0.3)])
    g = refine_local_goal(np.zeros(2), wall)
    assert g[1] < -0.3  # pushed well away (d_th,r = 1.2 m)
    a = avoidance_goal(np.zeros(2), wall, d_th_o=0.35)
    assert -0.1 < a[1] < 0.0  # a small step away from the wall
    far = wall + [0, 5.0]
    assert np.array_equal(refine_local_goal(np.array([0.2, 0.1]), far), [0.2, 0.1])
    assert np.array_equal(avoidance_goal(np.array([0.2, 0.1]), far), [0.2, 0.1])


@pytest.mark.parametrize("metric", ["euclidean", "sqeuclidean"])
def test_assignment_minimises_the_total_cost(metric):
    rng = np.random.default_rng(0)
    for n in (2, 3, 4, 5, 6):
        for _ in range(10):
            p, t = rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, (n, 2))
            c = np.linalg.norm(p[:, None] - t[None], axis=-1)
            c = c**2 if metric == "sqeuclidean" else c
            perm = assign_slots(p, t, metric)
            best = min(sum(c[i, s[i]] for i in range(n)) for s in itertools.permutations(range(n)))
            assert sum(c[i, perm[i]] for i in range(n)) == pytest.approx(best, abs=1e-9)
    for n in (10, 15):
        p, t = rng.uniform(-3, 3, (n, 2)), rng.uniform(-3, 3, (n, 2))
        c = np.linalg.norm(p[:, None] - t[None], axis=-1) ** (2 if metric == "sqeuclidean" else 1)
        r, k = linear_sum_assignment(c)
        perm = assign_slots(p, t, metric)
        assert c[np.arange(n), perm].sum() == pytest.approx(c[r, k].sum(), abs=1e-9)
    assert leader_of(np.array([2, 0, 1])) == 1


def test_consensus_and_reference_input():
    off = np.array([[0.0, 0.0], [-0.8, 0.0], [-0.8, 0.8]])
    pos = np.array([[1.0, 1.0], [0.2, 1.0], [0.2, 1.8]])  # exactly in formation
    assert formation_bias(pos, off) == pytest.approx(0.0, abs=1e-12)
    ref = consensus_reference(0, pos, off, local_goal=np.array([4.0, 1.0]))
    assert np.allclose(ref, [(1.0 + 1.0 + 4.0) / 3, 1.0])  # pulled 1/3 of the way to its goal
    v, w = reference_input(np.array([0, 0, 0.0]), np.array([0.25, 0.0]), 0.5, 0.22, 1.5)
    assert v == pytest.approx(0.11) and w == 0.0
    v, w = reference_input(np.array([0, 0, 0.0]), np.array([0.0, 2.0]), 0.5, 0.22, 1.5)
    assert v == pytest.approx(0.22) and w == pytest.approx(0.75)
    _, w_code = reference_input(np.array([0, 0, 0.0]), np.array([0.0, -2.0]), 0.5, 0.2, 1.5, "code")
    assert w_code == pytest.approx(-0.75)


def test_mpc_respects_bounds_and_the_safe_distance():
    """Eq. 8c-8f on a plan that has to give way: a neighbour sits on the straight line to the
    reference.  Every predicted position keeps |p - p_j| >= d_safe + eps (8f) with the solver's
    own slack eps in [eps_th, 0] (8e), to 1e-6 m of numerical tolerance: the solvers (tol 1e-4)
    end these solves with 8f at most 2e-7 m violated (IPOPT's figure; the default, fatrop, passes too), and a looser allowance would hide a shifted
    constraint (the former -1e-4 m did, and with eps = eps_th = -d_safe it tested d >= 0).  Not
    vacuous either: the slack stays small (d_safe + eps > 0.25 m) and 8f is active, so the robot plans
    round the neighbour at d_safe + eps instead of through it."""
    cfg = MPCConfig()
    assert cfg.d_safe + cfg.eps_min >= 0  # the squared form of 8f is valid (mpc module docstring)
    mpc = UnicycleMPC(cfg, 3)
    x = np.array([0.0, 0.0, 0.0])
    nbrs = np.array([[0.8, 0.05], [1.6, -0.3], [9.0, 9.0]])
    tol = 1e-6
    active = 0
    for _ in range(30):
        sol = mpc.solve(x, np.array([3.0, 0.0, 0.0]), np.array([0.22, 0.0]), nbrs)
        assert sol.ok
        assert np.all(sol.u[:, 0] >= -1e-7) and np.all(sol.u[:, 0] <= cfg.v_max + 1e-7)
        assert np.all(np.abs(sol.u[:, 1]) <= cfg.w_max + 1e-7)
        assert cfg.eps_min - 1e-7 <= sol.eps <= 1e-7
        bound = cfg.d_safe + sol.eps
        assert bound > 0.25, f"the slack gave up the safe distance: d_safe + eps = {bound:.3f} m"
        d = np.linalg.norm(sol.x[1:, None, :2] - nbrs[None], axis=-1)
        assert d.min() >= bound - tol, f"8f violated by {(bound - d.min()) * 1000:.4f} mm"
        active += d.min() < bound + 1e-3
        u = sol.u[0]
        x = x + cfg.dt * np.array([u[0] * np.cos(x[2]), u[0] * np.sin(x[2]), u[1]])
    assert active >= 20, f"8f bound only {active} of 30 plans: the case does not test it"


def test_selection_shrinks_at_once_and_expands_with_hysteresis():
    lib = deform_env.FormationLibrary.generated(4)
    sel = FormationSelector(lib, "line", margin=0.25, expand_hold_s=2.0, converged_bias=0.4)
    assert sel.update(1.2, 0.0, 0.1) and sel.current == "square"  # skips the triangle
    for _ in range(19):
        assert not sel.update(3.0, 0.0, 0.1)
    assert sel.update(3.0, 0.0, 0.1) and sel.current == "triangle"  # after 2 s, one step
    for _ in range(40):
        sel.update(3.0, 1.0, 0.1)  # not converged: stays
    assert sel.current == "triangle"


def test_the_team_widens_only_once_its_tail_has_left_the_neck():
    """``SelectionConfig.tail_clear``: the leader has left a 0.6 m neck and measures 3 m; the
    wider formation waits until no robot is on the neck's band any more."""
    lib = deform_env.FormationLibrary.generated(4)
    trail = NarrowTrail(reach=lib.gap)
    for x in np.arange(0.0, 3.0, 0.1):  # the leader's look-ahead bands span the neck, x = 0 .. 4.2
        trail.add(np.array([x, 0.0]), np.array([x + 1.3, 0.0]), 0.6)
    column = np.array([[5.0, 0.0], [4.5, 0.0], [4.0, 0.0], [3.5, 0.0]])  # the tail still in the neck
    assert trail.under(column) == 0.6
    assert trail.under(column + [2.5, 0.0]) == float("inf")  # every robot 1.8 m past its end: clear
    sel = FormationSelector(lib, "column", margin=0.25, expand_hold_s=2.0, converged_bias=0.4)
    for _ in range(40):
        assert not sel.update(3.0, 0.0, 0.1, expand_width=trail.under(column))
    for _ in range(40):
        sel.update(3.0, 0.0, 0.1, expand_width=None)  # the paper's rule: the leader's width alone
    assert sel.current != "column"


def test_theta_from_the_centroid_never_faces_back_down_the_path():
    """0.4.1: a leader behind the centroid has its refined goal behind it too; theta* then points
    along the team's mean look-ahead point, not back at the goal (12 robots in ``corridor``)."""
    centroid = np.array([3.4, 0.0])
    ahead = np.array([4.7, 0.1])  # the team's mean look-ahead point: the path runs to +x
    assert abs(centroid_heading(centroid, np.array([2.4, 0.1]), ahead) - np.arctan2(0.1, 1.3)) < 1e-12
    # a refined goal ahead of the centroid keeps the paper-style direction to it
    assert abs(centroid_heading(centroid, np.array([4.4, 0.5]), ahead) - np.arctan2(0.5, 1.0)) < 1e-12


def test_obstacle_memory_forgets_after_its_horizon():
    mem = ObstacleMemory(cell=0.1, memory_s=1.0)
    mem.add(np.array([[1.02, 2.03], [1.04, 2.01], [3.0, 3.0]]), t=0.0)
    assert len(mem) == 2  # one point per cell
    mem.add(np.array([[3.0, 3.0]]), t=0.9)
    mem.forget(1.5)
    assert np.allclose(mem.points(), [[3.0, 3.0]])


def test_released_profile_differs_where_the_code_does():
    paper, code = DeformConfig(), DeformConfig.released_code()
    assert paper.mpc.q == (0.1, 0.1, 0.0) and code.mpc.q == (1.0, 1.0, 0.0)
    assert paper.assignment.metric == "euclidean" and code.assignment.metric == "sqeuclidean"
    assert paper.goals.refine and not code.goals.refine
    assert code.control.form == "code" and code.mpc.d_safe == 0.4


def test_fatrop_and_ipopt_solve_the_same_problem():
    """fatrop's stage-ordered problem (the slack carried as a constant state) is the paper's:
    converged, fatrop and IPOPT on the reference layout give the same plan and the same slack.
    IPOPT on the stage-ordered layout (cold, IPOPT's own barrier start) may find the other
    local optimum of this nonconvex problem (the neighbour passed on the other side), so only
    its feasibility is checked."""
    from dataclasses import replace

    base = MPCConfig(tol=1e-8, hard_steps=0)  # compare converged solutions, not the default early stop; the hard rows: below
    fat = UnicycleMPC(replace(base, solver="fatrop"), 3)
    ipo = UnicycleMPC(replace(base, solver="ipopt_stagewise"), 3)
    ref = UnicycleMPC(base, 3)
    rng = np.random.default_rng(2)
    squeezed = 0
    for _ in range(6):
        x0 = np.array([0.0, 0.0, rng.uniform(-0.5, 0.5)])
        nbrs = np.array([[0.8, rng.uniform(-0.2, 0.2)], [1.6, -0.4], [9.0, 9.0]])
        args = (x0, np.array([3.0, rng.uniform(-1, 1), 0.0]), np.array([0.22, 0.0]), nbrs)
        fat.reset(), ipo.reset(), ref.reset()
        a, b, c = fat.solve(*args), ipo.solve(*args), ref.solve(*args)
        assert a.ok and b.ok and c.ok
        assert np.allclose(a.u, c.u, atol=2e-3) and np.allclose(a.x, c.x, atol=2e-3)
        assert abs(a.eps - c.eps) < 1e-4
        assert b.eps >= base.eps_min - 1e-7 and np.all(b.u[:, 0] <= base.v_max + 1e-7)
        squeezed += c.eps < -1e-3
    assert squeezed  # some cases use the slack, so the single slack is compared where it binds


@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "ipopt_stagewise"])
def test_the_hard_rows_hold_on_the_first_steps(solver):
    from dataclasses import replace

    from deform_policies.deform.mpc import separating_half_plane

    cfg = MPCConfig(solver=solver, hard_steps=3)
    mpc = UnicycleMPC(cfg, 2)
    x0 = np.array([0.0, 0.0, 0.0])
    nbrs = np.array([[0.32, 0.02, -0.2, 0.0], [5.0, 5.0, 0.0, 0.0]])  # one neighbour just ahead, coming closer
    planes = np.array([separating_half_plane(x0[:2], nb[:2], cfg.d_safe, cfg.hard_margin) for nb in nbrs])
    sol = mpc.solve(x0, np.array([3.0, 0.0, 0.0]), np.array([0.22, 0.0]), nbrs, planes)
    assert sol.ok
    for m in range(1, cfg.hard_steps + 1):
        assert planes[0, :2] @ sol.x[m, :2] >= planes[0, 2] - 1e-6, (m, sol.x[m])
    if solver == "ipopt":  # the paper's problem without them: its first step closes in
        free = UnicycleMPC(replace(cfg, hard_steps=0), 2).solve(x0, np.array([3.0, 0.0, 0.0]), np.array([0.22, 0.0]), nbrs)
        assert planes[0, :2] @ free.x[1, :2] < planes[0, 2]


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_a_solve_stopped_at_its_cap_is_applied_only_if_its_first_step_keeps_the_hard_rows(solver):
    """MPCConfig.accept_at_cap with a cap of 1 iteration: the unconverged first input is used
    when it keeps the half-plane, refused (ok False) when it does not.  (IPOPT names its cap in
    its status; fatrop's is read off its iteration count: it takes one more iteration.)"""
    from dataclasses import replace

    import numpy as np

    from deform_policies.deform.config import MPCConfig
    from deform_policies.deform.mpc import UnicycleMPC, separating_half_plane

    cfg = replace(MPCConfig(), max_iter=1, accept_at_cap=True, solver=solver)
    mpc = UnicycleMPC(cfg, 1)
    x0 = np.array([0.0, 0.0, 0.0])
    far = np.array([[5.0, 5.0, 0.0, 0.0]])
    sol = mpc.solve(x0, np.array([2.0, 0.0, 0.0]), np.array([0.22, 0.0]), far, separating_half_plane(x0[:2], far[0, :2], 0.3)[None])
    assert sol.capped and sol.ok and sol.iterations == (1 if solver == "ipopt" else 2)
    # the row x <= 0 (a = (-1, 0), b = 0): driving along +x breaks it, standing keeps it; x >= 0 is kept by both
    assert not mpc._first_step_keeps(x0, np.array([0.22, 0.0]), np.array([[-1.0, 0.0, 0.0]]))
    assert mpc._first_step_keeps(x0, np.array([0.0, 0.0]), np.array([[-1.0, 0.0, 0.0]]))
    assert mpc._first_step_keeps(x0, np.array([0.22, 0.0]), np.array([[1.0, 0.0, 0.0]]))
    strict = UnicycleMPC(replace(cfg, accept_at_cap=False), 1)
    assert not strict.solve(x0, np.array([2.0, 0.0, 0.0]), np.array([0.22, 0.0]), far, None).ok  # the paper's reading: a capped solve failed


def _neck_decisions(expand_from: str, steps: int = 40) -> list[str]:
    """The released profile's shape stage, 4 robots in a column heading +x: the leader at x = 5
    in open space, the last robot at x = 2.6 in a 0.6 m neck (walls y = +-0.3, x = 0 .. 3)."""
    from dataclasses import replace

    from deform_policies.deform.stages import ExpertState, WidthSelection, slot_offsets

    env = deform_env.parallel_env(scenario="corridor", num_robots=4)
    env.reset(seed=0)
    spec = env.team_spec
    c = DeformConfig.released_code()
    c = replace(c, selection=replace(c.selection, expand_from=expand_from, avoid_shrink=False))
    stage = WidthSelection(c)
    mem = ObstacleMemory()
    xs = np.arange(0.0, 3.0, 0.05)
    mem.add(np.vstack([np.column_stack([xs, np.full_like(xs, 0.3)]), np.column_stack([xs, np.full_like(xs, -0.3)])]), 0.0)
    state = ExpertState(spec, mem, "column", np.arange(4), 0, 0.0, np.zeros(4, bool), 0.0)
    stage.reset(spec, state)
    offsets = slot_offsets(spec, "column", 0.0)
    pos = offsets - offsets[0] + [5.0, 0.0]  # slot 0 (the leader) at x = 5, the formation error 0
    assert pos[:, 0].min() < 3.0  # the tail is in the neck
    view = TeamView(list(spec.agents), pos, np.zeros(4), np.zeros((4, 2)), pos + [spec.lookahead, 0.0], np.array([20.0, 0.0]), np.zeros((4, 1)), np.zeros((4, 1)))
    names = []
    for _ in range(steps):
        names.append(stage.decide(view, state).formation)
        state.t += spec.dt
    return names


def test_the_released_profile_widens_only_when_every_robot_has_room():
    """0.4.2, ``SelectionConfig.expand_from="team"`` (the released code's ``isExtendFRM``): the
    least of every robot's own width decides; the leader's alone would widen with the tail in
    the neck."""
    assert set(_neck_decisions("team")) == {"column"}
    assert _neck_decisions("leader")[-1] != "column"


@pytest.mark.slow
def test_the_released_profile_passes_the_corridor_where_it_stalled():
    """0.4.2: corridor seed 0 was truncated at 150 s (robot 0 held in avoidance mode in the
    funnel, the team widened to the square behind it); with theta* from the centroid and the
    shrink while robots avoid, as the released code does, it arrives (59.2 s when traced)."""
    from shared_episodes import shared_episode

    from deform_env.registry import make_policy

    assert make_policy("deform-released").config == DeformConfig.released_code()
    m = shared_episode("deform-released").metrics  # the episode the fingerprints read too
    assert m["success"], m


def _heading_with_leader(config: DeformConfig, leader: int) -> float:
    """theta* the shape stage gives for 4 robots in a line across a path that runs +x (y = -1.35,
    -0.45, 0.45, 1.35 at x = 0), every robot's look-ahead point the same path point (0.4, 0), no
    obstacle seen, robot ``leader`` in slot 0 (rad)."""
    from deform_policies.deform.stages import ExpertState, WidthSelection

    env = deform_env.parallel_env(scenario="open", num_robots=4)
    env.reset(seed=0)
    spec = env.team_spec
    stage = WidthSelection(config)
    perm = np.roll(np.arange(4), leader)  # robot `leader` holds slot 0
    state = ExpertState(spec, ObstacleMemory(), "line", perm, leader, None, np.zeros(4, bool), 0.0)
    stage.reset(spec, state)
    pos = np.column_stack([np.zeros(4), [-1.35, -0.45, 0.45, 1.35]])
    view = TeamView(list(spec.agents), pos, np.zeros(4), np.zeros((4, 2)), np.tile([0.4, 0.0], (4, 1)), np.array([20.0, 0.0]), np.zeros((4, 1)), np.zeros((4, 1)))
    return stage.decide(view, state).heading


def test_the_formation_heading_does_not_flip_with_the_leader():
    """obstacle_rich seed 5 (traced at 0.2): two robots standing across the path, with one
    look-ahead point, took turns as the leader; theta* measured from the leader jumped by about
    150 degrees at each change, each jump (over ``AssignmentConfig.heading_jump_deg``, 72)
    re-assigned the slots, which made the other robot the leader: 2,905 re-assignments, and a
    stall until the time limit.  Measured from the team's centroid (``WidthConfig.heading_from
    = "centroid"``, the default since 0.4.0) theta* is the same whichever robot leads.  The
    episode itself no longer stalls with the leader rule (other fixes keep the team out of that
    state), so this test, not the seed-5 episode, is the one that fails without the fix."""
    from dataclasses import replace

    def jump(config: DeformConfig) -> float:
        a, b = _heading_with_leader(config, 1), _heading_with_leader(config, 2)
        return abs(np.degrees(np.angle(np.exp(1j * (a - b)))))

    default = DeformConfig()
    assert jump(default) < 1e-9, "theta* changes with the leader"
    leader_rule = replace(default, width=replace(default.width, heading_from="leader"))
    assert jump(leader_rule) > default.assignment.heading_jump_deg  # what the centroid rule prevents
