"""Parameters of the DEFORM expert: one frozen dataclass per stage, Table I defaults.

``DeformConfig()`` is the paper's profile: Table I and the paper's method (its reading where the
code differs), with the robustness switches of ours on — ways on the obstacle memory, stall
recovery, deadlock yielding, and d_safe held by hard half-planes (``docs/history/robustness_traces.md``
gives each switch's cause and effect).  ``DeformConfig.paper_literal()`` switches all of them off:
the method exactly as written.  ``DeformConfig.released_code()`` has the values of the authors'
released code (``docs/released_code.md`` lists the differences).  Values the paper leaves open are
chosen here and marked "ours"; each switch's docstring says what its off value does.

Version history: 0.4.0 made the robustness switches the default (before, off by default and on
in ``DeformConfig.robust()``), measured theta* from the centroid by default, and replaced
``MPCConfig.reach_both`` by ``reach_predicts``.  0.4.1: theta* from the centroid never faces
back down the path (with 12 robots in ``corridor`` the formation turned round behind a leader at
the rear and held itself there), and ``SelectionConfig.tail_clear`` (a team widens only once its
last robot has left the neck).  0.4.2 (the default profile unchanged, bit for bit): the
released-code profile gains three rules of the released code that it lacked — theta* from the
centroid (``WidthConfig.heading_from="code"``), expansion only when every robot's own width
allows it (``SelectionConfig.expand_from="team"``), and the shrink while robots avoid
(``avoid_shrink``), which the traced stalls of that profile called for.  0.4.3 (every profile
unchanged, bit for bit): ``GoalConfig.solver`` selects the minimiser of Eqs. 2 and 4, the
compiled Gauss-Newton one or the L-BFGS-B of the versions before 0.3.  0.5.0: the default
profile's MPC (and the ablations' and the baselines' built on it) is solved by fatrop
(``MPCConfig.solver="fatrop"``) instead of IPOPT: the same problem, Eq. 8 with its single slack,
in stage order, warm-started in primal; converged, fatrop gives IPOPT's plan (within 2e-3 in
every input and state, a test without the hard rows), not bit for bit, so the default's
episodes differ from 0.4.3's.  At N = 15, IPOPT took 1.7-2.2 times fatrop's median time per
team step and 2.0-3.0 times its p95 (``benchmarks/expert_step.py --solvers fatrop,ipopt``, two
runs on a 2-core AMD EPYC).  The paper-literal and the
released-code profiles keep IPOPT and are unchanged, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

__all__ = [
    "WidthConfig",
    "GoalConfig",
    "SelectionConfig",
    "AssignmentConfig",
    "ControlConfig",
    "MPCConfig",
    "RecoveryConfig",
    "DeformConfig",
]


@dataclass(frozen=True)
class WidthConfig:
    """Width check (Eq. 3) and Algorithm 1.

    Attributes:
        i_max: most iterations of Algorithm 1 (ours; the paper gives none).
        w_th: stop iterating when the width changes by less than this, m (ours).
        theta_th_deg: stop when the shifted goal turns more than this from the path, deg (ours).
        region_extra: the region width R_m is the widest formation's width plus the selection
            margin plus this, m, so the widest formation can fit when the space is free (ours;
            the paper: "the width occupied by the widest pattern").
        per_side_cap: cap each side at R_m / 2 (code) — the paper's Eq. 3d/3e cap is w_mf.
        region_from_current: the code's R_m = current formation width + one gap.
        memory_s: obstacle points not seen again for this long are forgotten, s (ours).
        cell: resolution of the obstacle memory, m (the authors' map: 0.1).
        heading_from: where theta* is measured from: ``"centroid"`` (ours, the default: from the
            team's centroid to the refined goal, so theta* does not depend on which robot leads,
            and the line and square shapes, whose leader sits off-centre, are not turned; when
            the refined goal lies behind the centroid — the leader is behind it — from the
            centroid along the team's mean look-ahead point instead, so the formation never
            faces back down the path) or
            ``"leader"`` (the paper: from the leader, who runs the width check) or ``"code"``
            (the authors' released code: from the centroid to the leader's look-ahead point,
            recomputed every cycle, with no guard against facing back).
            ``docs/history/robustness_traces.md`` compares the two over 20 seeds of the paper's worlds.
    """

    i_max: int = 3
    w_th: float = 0.05
    theta_th_deg: float = 30.0
    region_extra: float = 0.2
    per_side_cap: bool = True
    region_from_current: bool = False
    memory_s: float = 30.0
    cell: float = 0.1
    heading_from: str = "centroid"


@dataclass(frozen=True)
class GoalConfig:
    """Refined local goal (Eq. 4) and obstacle-avoidance goal (Eq. 2), Table I.

    Attributes:
        refine: run Eq. 4 (the released code does not).
        w_r1: obstacle weight of Eq. 4.
        w_r2: goal weight of Eq. 4.
        d_th_r: obstacle distance considered by Eq. 4, m.
        w_o1: obstacle weight of Eq. 2.
        w_o2: current-position weight of Eq. 2.
        d_th_o: clearance that triggers the avoidance mode, and Eq. 2's threshold, m
            (measured from the robot centre to the nearest obstacle point).
        d_exit: clearance at which the avoidance mode ends, m (ours: d_th_o + 0.1).
        d_clear: Eq. 2's own threshold (ours: 0.35 m; code: 0.4 + its 0.1 m inflation).  With
            the paper's d_th,o itself as Eq. 2's threshold, Eq. 2's minimiser stays inside the
            zone that triggers the mode, so the mode could never end.
        avoid_progress: Eq. 2's anchor moves this far from the robot towards its way (its slot,
            or the planner's way point), m (ours; 0: Eq. 2 as written, anchored at the robot).
            In a neck narrower than 2 d_exit the avoidance mode cannot end, and Eq. 2 anchored at
            the robot then holds it where it is.
        solver: the minimiser of Eqs. 2 and 4: ``"gauss_newton"`` (compiled, the default since
            0.3) or ``"lbfgsb"`` (scipy's L-BFGS-B, the minimiser of the versions before 0.3,
            under which obstacle_rich seed 10 stalls without the robustness switches). The
            paper does not name its minimiser.

    The local goal's look-ahead distance along the guidance path is the env's (``TeamSpec.lookahead``,
    1.3 m as the code's ``forward_distance``), not a policy parameter.
    """

    refine: bool = True
    w_r1: float = 5.0
    w_r2: float = 3.0
    d_th_r: float = 1.2
    w_o1: float = 2.0
    w_o2: float = 8.0
    d_th_o: float = 0.2
    d_exit: float = 0.3
    d_clear: float | None = 0.35
    avoid_progress: float = 0.25
    solver: str = "gauss_newton"


@dataclass(frozen=True)
class SelectionConfig:
    """Choosing the formation from the width.

    Attributes:
        margin: a formation of width w fits a free band of width w + margin, m (ours: the robot
            diameter plus 2 cm on each side; the code's rule floor(w / gap) + 1 is margin 0).
        expand_hold_s: the wider space must persist this long before expanding, s (ours).
        converged_bias: expand only when the formation error (the code's FRMBias, m) is below (code).
        avoid_shrink: the code's rule "shrink one type every 2 s while robots are in avoid mode".
        while_avoiding: what selection does while some robot is in avoidance mode:
            ``"shrink_only"`` (ours: it may shrink, it does not expand) or ``"frozen"`` (the
            code: nothing, so one avoiding robot holds the whole team's formation).
        reconfigure: change formation with the width (False: the ablation "no reconfiguration",
            the team keeps its starting formation).
        expand_from: whose widths a wider formation must fit: ``"leader"`` (the paper: the
            leader's width check) or ``"team"`` (the released code's ``isExtendFRM``: the least
            of the widths every robot measures on its own look-ahead, so the team does not widen
            while any robot is still in a narrow passage).
        tail_clear: a wider formation must also fit the narrowest width the leader measured on
            a band some robot is still on (ours, :class:`~.selection.NarrowTrail`; False: the
            paper, the leader's present width alone, so the team widens as soon as its leader
            has left a neck, with the rest of the team still in it).
    """

    margin: float = 0.25
    expand_hold_s: float = 2.0
    converged_bias: float = 0.4
    avoid_shrink: bool = False
    while_avoiding: str = "shrink_only"
    reconfigure: bool = True
    tail_clear: bool = True
    expand_from: str = "leader"


@dataclass(frozen=True)
class AssignmentConfig:
    """Task assignment (Eq. 5) and its triggers.

    Attributes:
        metric: ``"euclidean"`` (paper) or ``"sqeuclidean"`` (code: ``ot.dist`` default).
        heading_jump_deg: re-assign when the formation heading jumps more than this (code: 72).
        stuck_bias: stuck if the formation error exceeds this (m) ...
        stuck_speed: ... and the leader moves slower than this (m/s) ...
        stuck_turn: ... and turns slower than this (rad/s) ...
        stuck_s: ... for this long, s (code: 0.6 m, 0.05 m/s, 0.07 rad/s, 2 s).
        enabled: assign slots by Eq. 5 (False: the ablation "no task assignment", robot i keeps
            slot i of every formation and robot 0 leads).
        heading_hold_s: after a re-assignment, a heading jump does not re-assign again for this
            long, s (0: the code's rule; ours > 0 breaks the cycle of
            ``docs/history/robustness_traces.md``, obstacle_rich seed 5, where each re-assignment
            changes the leader and so theta* again).
    """

    metric: str = "euclidean"
    heading_jump_deg: float = 72.0
    stuck_bias: float = 0.6
    stuck_speed: float = 0.05
    stuck_turn: float = 0.07
    stuck_s: float = 2.0
    enabled: bool = True
    heading_hold_s: float = 0.0


@dataclass(frozen=True)
class ControlConfig:
    """Reference input (Eq. 7).

    Attributes:
        x_th: distance threshold of Eq. 7a, m.
        v_max: reference speed limit, m/s (paper 0.22; code 0.2).
        w_max: reference turn-rate limit, rad/s.
        form: ``"paper"`` (w = w_max / pi * angle, signed) or ``"code"`` (0.75 (1 - cos) signed).
    """

    x_th: float = 0.5
    v_max: float = 0.22
    w_max: float = 1.5
    form: str = "paper"


@dataclass(frozen=True)
class MPCConfig:
    """MPC of Eq. 8 (Table I).

    Attributes:
        horizon: prediction steps M.
        dt: model step t_k, s.
        q: state weights (x, y, heading).
        r: input weights (v, w).
        w_eps: slack weight.
        eps_min: slack lower bound (eps_th).
        d_safe: inter-robot safe distance, m.
        v_max, w_max: input bounds, applied on every step.
        max_neighbours: neighbour slots in the solver; the nearest within reach are used.  A
            neighbour farther than v_max * M * dt + d_safe cannot bind, so with enough slots this
            equals "all other robots" (paper).
        predict_neighbours: predict each neighbour at its broadcast velocity over the horizon
            (ours; the paper holds them at their current positions, which lets two robots that
            approach each other both aim at where the other *was*).
        guard: a contact guard after the MPC (ours): a command whose next step would bring the
            robot within ``guard_margin`` of touching a teammate or a seen obstacle, and closer
            than it is now, has its forward speed set to zero (turning is kept).  Table I allows
            ``d_safe + eps_th = 0``, i.e. the MPC alone may let robots touch.
        guard_margin: m.
        guard_predicts: the guard compares the robot's next position with each teammate's next
            position predicted from its broadcast (v, heading), not with where it is now (ours;
            False: teammates treated as static).
        guard_turn_away: when the guard stops a robot for a seen obstacle ahead, it also turns
            away from it (ours; False: it keeps the MPC's turn, which for a robot whose target
            lies beyond the obstacle can be none at all, so it waits there for ever).
        hard_steps: Eq. 8f as a hard constraint on the first this many steps, as a separating
            half-plane per neighbour (ours; 0: the paper's problem, the slack alone, which with
            Table I's eps_th = -d_safe lets 8f shrink to d >= 0).  See :mod:`.mpc`.
        hard_margin: the half-planes aim for d_safe + 2 * hard_margin, m, for the model's
            forward-Euler step against the simulated motion (ours).
        fallback: what a robot does when its solve fails: ``"stop_turn"`` (ours: stand and turn
            towards the target, which cannot close on anyone) or ``"reference"`` (the code:
            the Eq. 7 input, which ignores teammates).
        reach_predicts: a neighbour enters the problem when one of its rows can bind within the
            horizon given its predicted motion, the same prediction Eq. 8f uses (ours; False: the
            static reach v_max M dt + d_safe, which misses a neighbour approaching from farther
            and keeps ones that cannot bind).  See ``MPCController.neighbours``.
        workers: processes that solve the robots' problems of one step in parallel (robot i in
            process ``i % workers``; 1: all in this one).  The commands do not depend on it.
        solver: ``"fatrop"`` (the default since 0.5.0; ours) or ``"ipopt"`` (the paper-literal and
            released-code profiles, and the default before 0.5.0): ``"ipopt"`` is IPOPT with
            MUMPS, warm-started in primal and dual, on the paper's problem (one slack);
            ``"fatrop"`` is fatrop, a structure-exploiting interior point method, on the same
            problem written in stage order with the slack carried as a constant state,
            warm-started in primal only.  ``"ipopt_stagewise"``: IPOPT on fatrop's
            stage-ordered problem, to compare the two.  See :mod:`.mpc`.
        fatrop_mu_init: fatrop's initial barrier parameter (``"fatrop"`` only; ours: 1e-4, with
            ``fatrop_bound_push``, lets the primal warm start count, as IPOPT's
            ``warm_start_init_point`` does; fatrop's own 1e-1 starts every solve afresh).
        fatrop_bound_push: fatrop's ``bound_push`` and ``bound_frac``: how far the slack of every
            inequality (the input and slack bounds, the Eq. 8f rows and the hard rows) starts
            inside its bound; the primal start itself is not moved (ours: 1e-8; fatrop's own
            1e-2).
        tol: the solver's tolerance (1e-4, chosen with IPOPT: its applied input then differed
            from a 1e-8 solve by 1e-5 in the median, and its solve was 30 % faster than at 1e-6).
        max_iter: the solver's iteration cap (fatrop stops after max_iter + 1 iterations).
        accept_at_cap: a solve stopped by ``max_iter`` is applied when its first step keeps
            every hard row (``hard_steps``; it also keeps its warm start), instead of counting
            as failed (ours; a real-time option for a low ``max_iter``, e.g. 25: with IPOPT the
            few solves that needed 100+ iterations set the team's worst step times).  Off by
            default.
    """

    horizon: int = 40
    dt: float = 0.1
    q: tuple[float, float, float] = (0.1, 0.1, 0.0)
    r: tuple[float, float] = (0.02, 0.02)
    w_eps: float = 100.0
    eps_min: float = -0.3
    d_safe: float = 0.3
    v_max: float = 0.22
    w_max: float = 1.5
    max_neighbours: int = 8
    predict_neighbours: bool = True
    guard: bool = True
    guard_margin: float = 0.03
    guard_predicts: bool = True
    guard_turn_away: bool = True
    hard_steps: int = 3
    hard_margin: float = 0.01
    fallback: str = "stop_turn"
    reach_predicts: bool = True
    workers: int = 1
    solver: str = "fatrop"
    fatrop_mu_init: float = 1e-4
    fatrop_bound_push: float = 1e-8
    tol: float = 1e-4
    max_iter: int = 200
    accept_at_cap: bool = False


@dataclass(frozen=True)
class RecoveryConfig:
    """Ways that exist and stall recovery (ours, all of it; on by default, off in
    :meth:`DeformConfig.paper_literal`; :mod:`.recovery`).

    Attributes:
        planner: a robot in formation mode whose straight line to its local goal passes within
            ``clearance`` of a seen obstacle point heads for the first corner of a short grid
            path instead (False: the paper's straight line).
        consensus_attached: Eq. 6 averages only the teammates that head straight for their
            slots (not those on a detour or avoiding), so the team does not wait for a robot
            held behind a wall (False: all teammates, the paper).
        clearance: the straight line is clear when no seen point lies within this, m (the robot
            radius 0.105 m plus 2.5 cm).
        sight: the way point is the farthest point of the grid path whose straight line from the
            robot keeps this clearance from every seen point, m (else ``clearance``): a path
            that hugs a wall corner is not cut at the robot's own width.
        inflation: grid cells nearer than this to a seen point are blocked, m.
        window: the planning grid spans the start and the goal plus this, m.
        cell: grid resolution, m (the obstacle memory's).
        clearance_weight: the path's step cost rises by up to this near the inflated obstacles.
        enabled: watch the team's progress along the guidance path and recover from stalls
            (False: no stall rule besides the code's stuck re-assignment).
        stall_s, stall_progress: stalled when the team's mean look-ahead point moved less than
            ``stall_progress`` m in ``stall_s`` s.
        reassign_first: the first answer to a stall is a fresh assignment (Eq. 5); the column
            mode follows if the team is still stalled.
        stall_metric: the cost of the assignment a stall triggers: ``"sqeuclidean"`` (ours: of
            the assignments with the same Euclidean cost — robots and slots along one line — it
            picks the one in which no two robots must pass each other) or ``"euclidean"``.
        settle_error: on the last stretch, where the look-ahead points rest on the goal, the
            team is stalled when the sum of the robots' distances to their slots stays above
            this (m) and fell by less than ``stall_progress`` in ``stall_s``.
        yield_s: two robots that have stood for this long short of their ways, nearer each other
            than d_safe + ``yield_near``, break the deadlock: the one with more room (the larger
            obstacle clearance) backs off ``yield_distance`` from the other, for ``yield_s``
            (0: never, the paper).
        spacing: trail distance between robots in the recovery column, m (> d_safe).
        trail_step: a trail point every this many metres; trail_points: the most kept per robot.
        exit_progress: leave the recovery mode after the mean look-ahead point moved this far, m ...
        max_s: ... or after this long, s.
    """

    planner: bool = True
    consensus_attached: bool = True
    clearance: float = 0.13
    sight: float = 0.25
    inflation: float = 0.16
    window: float = 1.5
    cell: float = 0.1
    clearance_weight: float = 2.0
    enabled: bool = True
    stall_s: float = 8.0
    stall_progress: float = 0.3
    reassign_first: bool = True
    stall_metric: str = "sqeuclidean"
    settle_error: float = 0.5
    yield_s: float = 3.0
    yield_near: float = 0.15
    yield_distance: float = 0.6
    spacing: float = 0.45
    trail_step: float = 0.05
    trail_points: int = 400
    exit_progress: float = 2.0
    max_s: float = 40.0


@dataclass(frozen=True)
class DeformConfig:
    """Every parameter of the expert (see the stage dataclasses); ``profile`` names the set
    (shown by ``repr(DeformPolicy(...))``)."""

    width: WidthConfig = field(default_factory=WidthConfig)
    goals: GoalConfig = field(default_factory=GoalConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    assignment: AssignmentConfig = field(default_factory=AssignmentConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    profile: str = "paper"

    @staticmethod
    def paper() -> DeformConfig:
        """Table I and the paper's method with our robustness switches (the default)."""
        return DeformConfig()

    @staticmethod
    def paper_literal() -> DeformConfig:
        """Table I and the paper's method as written: every robustness switch of ours off —
        theta* from the leader, Eq. 8f with its slack alone and all teammates within the static reach, the reference
        input on a failed solve, a guard that treats teammates as static, selection frozen while
        any robot avoids, straight lines to the slots, the consensus over all teammates, no stall
        recovery or deadlock yielding, and Eq. 2 anchored at the robot."""
        base = DeformConfig()
        return replace(
            base,
            profile="paper_literal",
            width=replace(base.width, heading_from="leader"),
            goals=replace(base.goals, avoid_progress=0.0),
            selection=replace(base.selection, while_avoiding="frozen", tail_clear=False),
            mpc=replace(base.mpc, hard_steps=0, fallback="reference", guard_predicts=False, guard_turn_away=False, reach_predicts=False, solver="ipopt"),
            recovery=replace(base.recovery, planner=False, consensus_attached=False, enabled=False, yield_s=0.0),
        )

    @staticmethod
    def released_code() -> DeformConfig:
        """The authors' released parameter values (``docs/released_code.md``), without their bugs,
        and none of our robustness switches (the released code has none of them).

        Besides the values, three rules of the released code (since 0.4.2): theta* from the
        centroid to the leader's look-ahead point (``heading_from="code"``); a wider formation
        must fit every robot's own width (``expand_from="team"``); and the shrink by one type
        every 2 s while robots avoid (``avoid_shrink``, with the code's threshold of 0 for N < 5
        raised to 1)."""
        base = DeformConfig.paper_literal()
        return replace(
            base,
            profile="released_code",
            width=replace(base.width, i_max=1, region_from_current=True, heading_from="code"),
            goals=replace(base.goals, refine=False, w_o1=1.0, w_o2=2.0, d_th_o=0.25, d_exit=0.45, d_clear=0.5),
            assignment=replace(base.assignment, metric="sqeuclidean"),
            control=replace(base.control, v_max=0.2, form="code"),
            mpc=replace(base.mpc, q=(1.0, 1.0, 0.0), r=(1.0, 5.0), w_eps=2e4, eps_min=-0.15, d_safe=0.4, max_neighbours=2, predict_neighbours=False),
            selection=replace(base.selection, margin=0.0, avoid_shrink=True, expand_from="team"),
        )

    # ------------------------------------------------------------------ ablations (issue 5)
    @staticmethod
    def no_reconfiguration() -> DeformConfig:
        """Ablation: the team keeps its starting formation (no width-driven switching)."""
        base = DeformConfig()
        return replace(base, profile="no_reconfiguration", selection=replace(base.selection, reconfigure=False))

    @staticmethod
    def no_assignment() -> DeformConfig:
        """Ablation: fixed slots, no optimal-transport assignment or leader remapping."""
        base = DeformConfig()
        return replace(base, profile="no_assignment", assignment=replace(base.assignment, enabled=False))

    @staticmethod
    def leader_heading() -> DeformConfig:
        """Variant: theta* measured from the leader, as in the paper (``WidthConfig.heading_from``)."""
        base = DeformConfig()
        return replace(base, profile="leader_heading", width=replace(base.width, heading_from="leader"))

    @staticmethod
    def no_refinement() -> DeformConfig:
        """Ablation: the local goal is not refined (Eq. 4 off)."""
        base = DeformConfig()
        return replace(base, profile="no_refinement", goals=replace(base.goals, refine=False))
