"""``DeformPolicy``: the DEFORM pipeline as a scripted team policy (registry key ``deform``).

Each control step, from the observations only (and the team's own shared state):

1. decode the team broadcast and add the depth cameras' hits to the shared obstacle memory;
2. the leader (the robot in slot 0) runs Algorithm 1 on its look-ahead point: width check
   (Eq. 3), shifted goal, refined goal (Eq. 4), width re-check -> w_c*, heading theta*;
3. formation selection from w_c* (shrink at once; expand after the space persisted and the
   formation converged);
4. task assignment (Eq. 5, ``ot.emd``) and leader remapping on a formation change, a heading
   jump of more than 72 degrees, or when stuck;
5. for every robot: in formation mode its local goal is its slot of the formation placed with
   its centroid on the refined goal, its reference state is the consensus of Eq. 6 and its
   reference input Eq. 7; in obstacle-avoidance mode (its lidar clearance below d_th,o) the
   target is the avoidance goal of Eq. 2 instead;
6. the MPC of Eq. 8 per robot (all other robots within reach as neighbours), falling back to the
   reference input if a solve fails; then the contact guard (ours, ``MPCConfig.guard``).

Steps 2-3 and 6 are stage objects (:mod:`.stages`): a baseline passes its own through the
constructor (``shape_stage=``, ``controller=``) and reuses the rest.

With ``target_formation`` set (the convergence experiments of Table II) the team does not
navigate: it forms the given shape around its starting centroid, heading along its start
heading, and holds it.

Choices the paper leaves open are documented in :mod:`.config` and in the module docstrings of
the stages.  ``diagnostics`` counts what ran: assignments, avoidance steps, guard stops and the
stages' own counters (``mpc_solves`` and ``mpc_failures`` for the MPC).
"""

from __future__ import annotations

import time
from collections import defaultdict, deque

import numpy as np

from deform_env.geometry import wrap_angle
from deform_env.policy import Policy
from deform_env.spec import TeamSpec

from ..common import ObstacleMemory, TeamView, local_obstacles, mean_heading
from .assignment import assign_slots, leader_of
from .config import DeformConfig
from .consensus import consensus_reference, formation_bias, reference_input
from .goals import avoidance_goal
from .recovery import ColumnFollow, LocalPlanner, StallMonitor
from .stages import Controller, ExpertState, MPCController, ShapeStage, WidthSelection, slot_offsets

__all__ = ["DeformPolicy", "contact_guard"]

#: the expert's profiles by name: ``DeformPolicy.from_profile(name)``
PROFILES = ("paper", "paper_literal", "released_code", "no_reconfiguration", "no_assignment", "no_refinement", "leader_heading")


def contact_guard(
    spec: TeamSpec,
    margin: float,
    i: int,
    view: TeamView,
    perm: np.ndarray,
    obstacle_pts: np.ndarray,
    v: float,
    w: float,
    predict: bool = False,
    turn_away: bool = False,
) -> tuple[float, float, bool]:
    """The contact guard (``MPCConfig.guard``, ours).

    If one step of (v, w) would bring robot i within ``margin`` (m) of touching a teammate or a
    seen obstacle, and closer than it is now, its forward speed becomes zero.  Facing a
    teammate, the robot in the higher slot (``perm``) yields: it also turns away from the
    teammate, so two robots never wait for each other (the lower slot keeps its turn command
    and goes on once the way is clear).  With ``predict`` each teammate's next position is
    predicted from its measured speed and heading (``MPCConfig.guard_predicts``).  With
    ``turn_away`` a robot stopped by an obstacle also turns away from it
    (``MPCConfig.guard_turn_away``).  Returns ``(v, w, blocked)``.
    """
    p, th = view.pos[i], view.heading[i]
    nxt = p + v * spec.dt * np.array([np.cos(th + 0.5 * w * spec.dt), np.sin(th + 0.5 * w * spec.dt)])
    others = view.pos
    if predict:
        others = view.pos + (view.vel[:, 0] * spec.dt)[:, None] * np.column_stack([np.cos(view.heading), np.sin(view.heading)])
    d_now = np.linalg.norm(view.pos - p, axis=1)
    d_next = np.linalg.norm(others - nxt, axis=1)
    d_now[i] = d_next[i] = np.inf
    hit = np.flatnonzero((d_next < 2 * spec.radius + margin) & (d_next < d_now))
    if len(hit):
        j = int(hit[np.argmin(d_next[hit])])
        if perm[i] > perm[j]:
            away = np.arctan2(*(p - view.pos[j])[::-1])
            err = float(wrap_angle(away - th))
            return 0.0, float(np.clip(2.0 * err, -spec.w_max, spec.w_max)), True
        return 0.0, w, True
    if len(obstacle_pts):
        o_now = np.linalg.norm(obstacle_pts - p, axis=1)
        o_next = np.linalg.norm(obstacle_pts - nxt, axis=1)
        hit = np.flatnonzero((o_next < spec.radius + margin) & (o_next < o_now))
        if len(hit):
            if turn_away:
                k = hit[np.argmin(o_now[hit])]
                away = np.arctan2(*(p - obstacle_pts[k])[::-1])
                return 0.0, float(np.clip(2.0 * wrap_angle(away - th), -spec.w_max, spec.w_max)), True
            return 0.0, w, True
    return v, w, False


class DeformPolicy(Policy):
    """The DEFORM expert.

    Args:
        config: parameters (default: the paper's Table I profile).
        target_formation: form and hold this formation instead of navigating (Table II mode).
        shape_stage: the formation-selection stage (default :class:`~.stages.WidthSelection`).
        controller: the per-robot controller (default :class:`~.stages.MPCController`).
    """

    def __init__(
        self,
        config: DeformConfig | None = None,
        target_formation: str | None = None,
        shape_stage: ShapeStage | None = None,
        controller: Controller | None = None,
    ) -> None:
        self.config = config if config is not None else DeformConfig()
        self.target_formation = target_formation
        self.shape_stage = shape_stage if shape_stage is not None else WidthSelection(self.config)
        self.controller = controller if controller is not None else MPCController(self.config)
        self.spec: TeamSpec | None = None

    def __repr__(self) -> str:
        stages = f"{type(self.shape_stage).__name__}, {type(self.controller).__name__}"
        held = f", target_formation={self.target_formation!r}" if self.target_formation else ""
        return f"{type(self).__name__}(profile={self.config.profile!r}{held}; stages: {stages})"

    @classmethod
    def from_profile(cls, profile: str = "paper", target_formation: str | None = None) -> DeformPolicy:
        """The expert with a named :class:`DeformConfig` profile (one of ``PROFILES``)."""
        if profile not in PROFILES:
            raise ValueError(f"unknown DEFORM profile {profile!r}; known: {', '.join(PROFILES)}")
        return cls(getattr(DeformConfig, profile)(), target_formation=target_formation)

    # ------------------------------------------------------------------------------ reset
    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        c = self.config
        self.spec = spec
        self.lib = spec.library
        n = spec.num_robots
        self.memory = ObstacleMemory(c.width.cell, c.width.memory_s)
        start = self.lib[self.target_formation or spec.start_formation].name
        self.state = ExpertState(spec, self.memory, start, np.arange(n), 0, None, np.zeros(n, bool), 0.0)
        self.shape_stage.reset(spec, self.state)
        self.controller.reset(spec, seed)
        self.anchor: np.ndarray | None = None
        self._stuck_for = 0.0
        self._recovery_until = -1.0
        self._last_assign_t = -np.inf
        self._need_assign = True
        self._stall_assign = False
        self.history: list[str] = [start]
        self.assign_log: list[tuple[float, str]] = []
        self.counts = {"assignments": 0, "avoid_steps": 0, "guard_stops": 0, "detour_steps": 0, "stall_reassignments": 0, "recovery_entries": 0, "recovery_steps": 0}
        self.planner = LocalPlanner(c.recovery)
        self.monitor = StallMonitor(c.recovery, spec.dt)
        self.column = ColumnFollow(c.recovery, n)
        self._stall_point: np.ndarray | None = None
        self._settle: deque[float] = deque(maxlen=self.monitor.n + 1)
        self._still_for = np.zeros(n)
        self._yield_until = np.full(n, -np.inf)
        self._yield_to = np.zeros((n, 2))
        self.counts["yields"] = 0
        self.timing: dict[str, list[float]] = defaultdict(list)
        self._target: dict | None = None
        self._goals = np.zeros((n, 2))

    # the team state, by its familiar names
    @property
    def perm(self) -> np.ndarray:
        """``(N,)`` robot i holds slot ``perm[i]``."""
        return self.state.perm

    @property
    def leader(self) -> int:
        return self.state.leader

    @property
    def heading(self) -> float | None:
        """The current formation heading, rad."""
        return self.state.heading

    @property
    def avoid(self) -> np.ndarray:
        return self.state.avoid

    @property
    def t(self) -> float:
        return self.state.t

    @property
    def diagnostics(self) -> dict[str, int]:
        """Counters of what ran: the policy's own and its stages' (see the module docstring)."""
        return {**self.controller.diagnostics, **self.counts, **self.shape_stage.diagnostics}

    # ------------------------------------------------------------------------------ stages
    def _hold(self, view: TeamView) -> tuple[np.ndarray, float, float]:
        """Table II mode: the commanded shape around the starting centroid, at the start heading."""
        if self.anchor is None:
            self.anchor = view.pos.mean(axis=0)
            self._hold_heading = mean_heading(view.heading)
        heading = self._hold_heading
        bias = formation_bias(view.pos, slot_offsets(self.spec, self.state.formation, heading)[self.state.perm])
        return self.anchor, heading, bias

    # ------------------------------------------------------------------------------ act
    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.spec is None:
            raise RuntimeError("DeformPolicy.act() before reset(spec)")
        c, spec, st = self.config, self.spec, self.state
        t0 = time.perf_counter()
        view = TeamView.decode(spec, observations)
        dt = spec.dt
        # 1. perception: the shared obstacle memory from the depth cameras
        self.memory.observe(spec, view, st.t)
        clear, local_pts = local_obstacles(spec, view, self.memory, 1.5)
        t1 = time.perf_counter()
        self.timing["perception"].append(t1 - t0)

        # 2-3. width detection by the leader and formation selection
        old_form = st.formation
        if self.target_formation is None:
            d = self.shape_stage.decide(view, st)
            st.formation, anchor, heading, bias = d.formation, d.anchor, d.heading, d.bias
        else:
            anchor, heading, bias = self._hold(view)
        t2 = time.perf_counter()
        self.timing["width"].append(t2 - t1)

        # recovery (ours, RecoveryConfig): progress along the guidance path
        rc = c.recovery
        look = view.lookahead.mean(axis=0)
        if rc.enabled and self.target_formation is None:
            self._watch_progress(view, look)

        # 4. task assignment and leader remapping
        reason = "start" if self._need_assign else ""
        if st.formation != old_form:
            self.history.append(st.formation)
            self._need_assign, reason = True, "formation"
        held = st.t - self._last_assign_t < c.assignment.heading_hold_s - 1e-9
        if st.heading is not None and not held and abs(wrap_angle(heading - st.heading)) > np.radians(c.assignment.heading_jump_deg):
            self._need_assign, reason = True, "heading"
        lv = view.vel[st.leader]
        if bias > c.assignment.stuck_bias and abs(lv[0]) < c.assignment.stuck_speed and abs(lv[1]) < c.assignment.stuck_turn:
            self._stuck_for += dt
            if self._stuck_for >= c.assignment.stuck_s:
                self._need_assign, self._stuck_for, reason = True, 0.0, "stuck"
        else:
            self._stuck_for = 0.0
        st.heading = heading
        offsets = slot_offsets(spec, st.formation, heading)  # per slot
        slot_goals = anchor + offsets
        if self._need_assign and not c.assignment.enabled:
            self._need_assign = False  # fixed slots: robot i keeps slot i
        if self._stall_assign:
            self._need_assign, reason, self._stall_assign = True, "stall", False
        if self._need_assign:
            st.perm = assign_slots(view.pos, slot_goals, c.recovery.stall_metric if reason == "stall" else c.assignment.metric)
            st.leader = leader_of(st.perm)
            self._need_assign = False
            self.counts["assignments"] += 1
            self.assign_log.append((round(st.t, 1), reason))
            self._last_assign_t = st.t
            if reason == "stuck":
                self._recovery_until = st.t + c.assignment.stuck_s  # shown as "recovery" for as long as it took to detect
        off_r = offsets[st.perm]  # per robot
        goals_r = slot_goals[st.perm]
        self._goals = goals_r
        t3 = time.perf_counter()
        self.timing["assignment"].append(t3 - t2)

        # 5-6. per robot: mode, reference, controller, guard
        g = c.goals
        n = len(view.agents)
        for i in range(n):
            st.avoid[i] = clear[i] < (g.d_exit if st.avoid[i] else g.d_th_o)
        ways = self._ways(view, goals_r, local_pts)  # robots that do not head straight for their slot: their way point
        attached = ~st.avoid & np.array([w is None for w in ways])
        yields = self._yields(view, goals_r, ways, local_pts, clear) if rc.yield_s > 0 and self.target_formation is None else {}
        jobs = []
        for i in range(n):
            state = np.array([view.pos[i, 0], view.pos[i, 1], view.heading[i]])
            if i in yields:
                target = yields[i]
            elif st.avoid[i]:
                self.counts["avoid_steps"] += 1
                anchor = view.pos[i]
                if g.avoid_progress > 0:
                    d = (ways[i] if ways[i] is not None else goals_r[i]) - view.pos[i]
                    dist = float(np.hypot(*d))
                    if dist > 1e-9:
                        anchor = view.pos[i] + min(g.avoid_progress, dist) / dist * d
                target = avoidance_goal(anchor, local_pts[i], g.w_o1, g.w_o2, g.d_clear if g.d_clear is not None else g.d_th_o, g.solver)
            elif ways[i] is not None:
                target = ways[i]
            else:
                target = consensus_reference(i, view.pos, off_r, goals_r[i], attached if rc.consensus_attached else None)
            v_r, w_r = reference_input(state, target, c.control.x_th, c.control.v_max, c.control.w_max, c.control.form)
            jobs.append((i, state, target, v_r, w_r))
        if isinstance(self.controller, MPCController):
            commands = self.controller.command_many(view, jobs)
        else:
            commands = [self.controller.command(i, view, state, target, v_r, w_r, local_pts[i]) for i, state, target, v_r, w_r in jobs]
        out: dict[str, np.ndarray] = {}
        for i, agent in enumerate(view.agents):
            v, w = commands[i]
            if c.mpc.guard and v > 0:
                v, w, blocked = contact_guard(spec, c.mpc.guard_margin, i, view, st.perm, local_pts[i], v, w, c.mpc.guard_predicts, c.mpc.guard_turn_away)
                self.counts["guard_stops"] += int(blocked)
            out[agent] = spec.action_from_command(v, w)
        self.timing["mpc"].append(time.perf_counter() - t3)
        self.timing["total"].append(time.perf_counter() - t0)
        st.t += dt
        self._target = {
            "name": st.formation,
            "heading": float(heading),
            "positions": goals_r.copy(),
            "assignment": {a: int(st.perm[i]) for i, a in enumerate(view.agents)},
            "leader": view.agents[st.leader],
            "modes": ["avoidance" if st.avoid[i] else ("recovery" if self.column.active or st.t <= self._recovery_until else "formation") for i in range(len(view.agents))],
        }
        return out

    # ------------------------------------------------------------------------------ recovery (ours)
    def _watch_progress(self, view: TeamView, look: np.ndarray) -> None:
        """Stall detection and the recovery mode (``RecoveryConfig``; :mod:`.recovery`)."""
        st = self.state
        self.column.record(view.pos)
        if self.column.active:
            self.counts["recovery_steps"] += 1
            if self.column.should_exit(st.t, look):
                self.column.active = False
                self.monitor.clear()
                self._need_assign = True  # back to the formation, assigned afresh
            return
        rc = self.config.recovery
        if np.linalg.norm(view.goal - look) < 0.05:  # the last stretch: the look-ahead points rest on the goal
            self.monitor.clear()
            err = float(np.linalg.norm(view.pos - self._goals, axis=1).sum()) if len(self._goals) == len(view.pos) else 0.0
            self._settle.append(err)
            if len(self._settle) > self.monitor.n and err > rc.settle_error and self._settle[0] - err < rc.stall_progress:
                self._settle.clear()
                self._stall_assign = True  # the team stands short of its slots: re-assign, never the column here
                self.counts["stall_reassignments"] += 1
            return
        self._settle.clear()
        if not self.monitor.update(look):
            return
        self.monitor.clear()
        escalate = self._stall_point is not None and np.hypot(*(look - self._stall_point)) < rc.exit_progress
        self._stall_point = look.copy()
        if rc.reassign_first and not escalate:
            self._stall_assign = True
            self.counts["stall_reassignments"] += 1
            return
        direction = float(np.arctan2(*(look - view.pos.mean(axis=0))[::-1]))
        self.column.start(view.pos, direction, st.t, look)
        self.counts["recovery_entries"] += 1

    def _yields(self, view: TeamView, goals_r: np.ndarray, ways: list, local_pts: list[np.ndarray], clear: np.ndarray) -> dict[int, np.ndarray]:
        """Deadlock breaking (``RecoveryConfig.yield_s``): per yielding robot, the point it backs off to."""
        rc, st, dt = self.config.recovery, self.state, self.spec.dt
        n = len(view.agents)
        want = np.array([ways[i] if ways[i] is not None else goals_r[i] for i in range(n)])
        short = np.linalg.norm(want - view.pos, axis=1) > 0.3
        still = np.abs(view.vel[:, 0]) < 0.02
        self._still_for = np.where(still & short, self._still_for + dt, 0.0)
        out = {i: self._yield_to[i] for i in range(n) if st.t < self._yield_until[i]}
        d = np.linalg.norm(view.pos[:, None] - view.pos[None], axis=-1)
        near = self.config.mpc.d_safe + rc.yield_near
        for i in range(n):
            if i in out or self._still_for[i] < rc.yield_s - 1e-9:
                continue
            for j in range(n):
                if j == i or d[i, j] >= near or self._still_for[j] < rc.yield_s - 1e-9:
                    continue
                if (clear[i], -st.perm[i]) < (clear[j], -st.perm[j]):
                    continue  # j has more room: j yields
                away = (view.pos[i] - view.pos[j]) / max(d[i, j], 1e-9)
                back, _ = self.planner.waypoint(view.pos[i], view.pos[i] + rc.yield_distance * away, local_pts[i])
                self._yield_to[i], self._yield_until[i] = back, st.t + rc.yield_s
                self._still_for[i] = self._still_for[j] = 0.0
                out[i] = back
                self.counts["yields"] += 1
                break
        return out

    def _ways(self, view: TeamView, goals_r: np.ndarray, local_pts: list[np.ndarray]) -> list[np.ndarray | None]:
        """Per robot: the point it heads for instead of its Eq. 6 reference, or None (straight to
        its slot).  In the recovery column every robot follows its predecessor's trail (the
        leader the guidance path); otherwise a robot whose straight line to its slot passes a
        seen obstacle takes the planner's way (``RecoveryConfig.planner``)."""
        rc = self.config.recovery
        n = len(view.agents)
        ways: list[np.ndarray | None] = [None] * n
        if self.column.active:
            goals = self.column.targets(view.pos)
            goals[self.column.order[0]] = view.lookahead[self.column.order[0]]
        elif rc.planner:
            goals = {i: goals_r[i] for i in range(n)}
        else:
            return ways
        for i, goal in goals.items():
            mid, half = 0.5 * (view.pos[i] + goal), 0.5 * float(np.hypot(*(goal - view.pos[i])))
            pts = np.vstack([local_pts[i], self.memory.near(mid, half + 3.0 * rc.window)])
            way, how = self.planner.waypoint(view.pos[i], goal, pts)
            if self.column.active or how != "straight":
                ways[i] = way
                self.counts["detour_steps"] += int(how != "straight")
        return ways

    # ------------------------------------------------------------------------------ diagnostics
    def intended_formation(self) -> dict | None:
        """The current target: formation name, heading, slot positions per robot, assignment,
        leader, and each robot's mode: ``"avoidance"`` (Eq. 2), ``"recovery"`` (for ``stuck_s``
        after a re-assignment because the team was stuck) or ``"formation"``."""
        return self._target

    def formation_history(self) -> list[str]:
        """Names of the formations used, in order."""
        return list(self.history)

    def current_leader(self) -> str | None:
        return None if self._target is None else self._target["leader"]

    def stage_times(self) -> dict[str, float]:
        """Median compute time per stage, ms."""
        return {k: 1000.0 * float(np.median(v)) for k, v in self.timing.items() if v}
