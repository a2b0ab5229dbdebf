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
   reference input if a solve fails.

With ``target_formation`` set (the convergence experiments of Table II) the team does not
navigate: it forms the given shape around its starting centroid, heading along its start
heading, and holds it.

Choices the paper leaves open are documented in :mod:`.config` and in the module docstrings of
the stages.
"""

from __future__ import annotations

import time
from collections import defaultdict

import numpy as np

from deform_env.formations import rotate
from deform_env.spec import TeamSpec

from .assignment import assign_slots, leader_of
from .config import DeformConfig
from .consensus import consensus_reference, formation_bias, reference_input
from .goals import avoidance_goal, refine_local_goal
from .mpc import UnicycleMPC
from .perception import ObstacleMemory, TeamView, local_obstacles
from .selection import FormationSelector
from .width import find_max_feasible_width

__all__ = ["DeformPolicy"]


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


class DeformPolicy:
    """The DEFORM expert.

    Args:
        config: parameters (default: the paper's Table I profile).
        target_formation: form and hold this formation instead of navigating (Table II mode).
    """

    def __init__(self, config: DeformConfig | None = None, target_formation: str | None = None) -> None:
        self.config = config if config is not None else DeformConfig()
        self.target_formation = target_formation
        self.spec: TeamSpec | None = None

    # ------------------------------------------------------------------------------ reset
    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        c = self.config
        self.spec = spec
        self.lib = spec.library
        n = spec.num_robots
        self.memory = ObstacleMemory(c.width.cell, c.width.memory_s)
        start = self.target_formation or spec.start_formation
        self.selector = FormationSelector(
            self.lib, self.lib[start].name, c.selection.margin, c.selection.expand_hold_s, c.selection.converged_bias
        )
        self._make_controllers(n)
        self.perm = np.arange(n)  # robot i holds slot perm[i]
        self.leader = 0
        self.heading: float | None = None
        self.anchor: np.ndarray | None = None
        self.avoid = np.zeros(n, bool)
        self.t = 0.0
        self._stuck_for = 0.0
        self._need_assign = True
        self.history: list[str] = [self.selector.current]
        self.assign_log: list[tuple[float, str]] = []
        self.width_log: list[float] = []
        self.diagnostics = {"mpc_failures": 0, "mpc_solves": 0, "assignments": 0, "avoid_steps": 0, "guard_stops": 0}
        self.timing: dict[str, list[float]] = defaultdict(list)
        self._target: dict | None = None
        self._goals = np.zeros((n, 2))

    def _make_controllers(self, n: int) -> None:
        """The per-robot MPC solvers used by :meth:`_control` (subclasses with another controller
        override both).  Solvers with K = 0, 1, 2, 3, 4, 6, 8 ... neighbour slots: each robot
        uses the smallest that holds every teammate within reach (the others cannot bind within
        the horizon)."""
        c = self.config
        self._reach = c.mpc.v_max * c.mpc.horizon * c.mpc.dt + c.mpc.d_safe
        k = min(n - 1, c.mpc.max_neighbours)
        self._k_ladder = sorted({kk for kk in (0, 1, 2, 3, 4, 6, 8) if kk < k} | {k})
        self.mpcs = [{kk: UnicycleMPC(c.mpc, kk) for kk in self._k_ladder} for _ in range(n)]
        self._last_k = [self._k_ladder[-1]] * n

    # ------------------------------------------------------------------------------ helpers
    def _offsets(self, name: str, heading: float) -> np.ndarray:
        """Slot offsets of each slot, relative to the slot centroid, in the world frame."""
        slots = self.lib[name].slots
        return rotate(slots - slots.mean(axis=0), heading)

    def _guard(self, i: int, view: TeamView, obstacle_pts: np.ndarray, v: float, w: float) -> tuple[float, float, bool]:
        """The contact guard (``MPCConfig.guard``).

        If one step of (v, w) would bring robot i within ``guard_margin`` of touching a teammate or
        a seen obstacle, and closer than it is now, its forward speed becomes zero.  Facing a
        teammate, the robot in the higher slot yields: it also turns away from the teammate, so
        two robots never wait for each other (the lower slot keeps its turn command and goes on
        once the way is clear).  Returns ``(v, w, blocked)``.
        """
        spec, m = self.spec, self.config.mpc.guard_margin
        p, th = view.pos[i], view.heading[i]
        nxt = p + v * spec.dt * np.array([np.cos(th + 0.5 * w * spec.dt), np.sin(th + 0.5 * w * spec.dt)])
        d_now = np.linalg.norm(view.pos - p, axis=1)
        d_next = np.linalg.norm(view.pos - nxt, axis=1)
        d_now[i] = d_next[i] = np.inf
        hit = np.flatnonzero((d_next < 2 * spec.radius + m) & (d_next < d_now))
        if len(hit):
            j = int(hit[np.argmin(d_next[hit])])
            if self.perm[i] > self.perm[j]:
                away = np.arctan2(*(p - view.pos[j])[::-1])
                err = _wrap(away - th)
                return 0.0, float(np.clip(2.0 * err, -spec.w_max, spec.w_max)), True
            return 0.0, w, True
        if len(obstacle_pts):
            o_now = np.linalg.norm(obstacle_pts - p, axis=1)
            o_next = np.linalg.norm(obstacle_pts - nxt, axis=1)
            if np.any((o_next < spec.radius + m) & (o_next < o_now)):
                return 0.0, w, True
        return v, w, False

    def _formation_stage(self, view: TeamView) -> tuple[np.ndarray, float, float]:
        """Steps 2-3: width detection by the leader and formation selection.

        Updates ``self.selector`` and returns ``(anchor, heading, bias)``: where the formation's
        centroid goes (m), its heading (rad) and the current formation error (m).  Subclasses
        (other shape-selection rules) override this.
        """
        c, spec = self.config, self.spec
        dt = spec.dt
        if self.target_formation is None:
            li = self.leader
            p_c, p_g = view.pos[li], view.lookahead[li]
            near_goal = np.linalg.norm(view.goal - p_g) < 1e-3
            widest = self.lib.widest.width
            current_w = self.lib[self.selector.current].width
            r_m = (current_w + self.lib.gap if c.width.region_from_current else widest + c.selection.margin + c.width.region_extra)
            cap = r_m / 2
            pts = self.memory.near(p_c, np.hypot(r_m, 2.0 * spec.lookahead) + 1.0)
            refine = None
            if c.goals.refine:
                g = c.goals
                refine = lambda p: refine_local_goal(p, self.memory.near(p, g.d_th_r + 1.0), g.w_r1, g.w_r2, g.d_th_r)  # noqa: E731
            det = find_max_feasible_width(p_c, p_g, pts, r_m, cap, c.width.i_max, c.width.w_th, np.radians(c.width.theta_th_deg), refine)
            self.width_log.append(det.width)
            anchor = view.goal.copy() if near_goal else det.refined_goal
            if self.heading is not None and (near_goal or np.hypot(*(det.refined_goal - p_c)) < 0.3):
                heading = self.heading  # the last stretch: keep the orientation the team arrives in
            else:
                heading = det.heading
            offsets_now = self._offsets(self.selector.current, heading)
            bias = formation_bias(view.pos, offsets_now[self.perm])
            if c.selection.reconfigure and not any(self.avoid):
                self.selector.update(det.width, bias, dt)
        else:
            if self.anchor is None:
                self.anchor = view.pos.mean(axis=0)
                self.heading = float(np.arctan2(np.sin(view.heading).mean(), np.cos(view.heading).mean()))
            anchor, heading = self.anchor, self.heading
            bias = formation_bias(view.pos, self._offsets(self.selector.current, heading)[self.perm])
        return anchor, heading, bias

    def _control(
        self, i: int, view: TeamView, state: np.ndarray, target: np.ndarray, v_r: float, w_r: float, obstacle_pts: np.ndarray
    ) -> tuple[float, float]:
        """Step 6: the MPC of Eq. 8 for robot i towards ``target`` (m) with reference input
        ``(v_r, w_r)`` (m/s, rad/s); ``obstacle_pts (K, 2)`` are the obstacle points robot i
        knows near it (the MPC does not use them: Eq. 8 has no obstacle term).  Falls back to the reference input if the solve fails.
        Returns ``(v, w)``.  Subclasses (other controllers) override this."""
        c = self.config
        d = np.linalg.norm(view.pos - view.pos[i], axis=1)
        order = [j for j in np.argsort(d, kind="stable") if j != i and d[j] <= self._reach]
        kk = next((x for x in self._k_ladder if x >= len(order)), self._k_ladder[-1])
        mpc = self.mpcs[i][kk]
        if self._last_k[i] != kk:
            mpc.take_warm_start(self.mpcs[i][self._last_k[i]])
            self._last_k[i] = kk
        sel = order[:kk]
        nbrs = view.pos[sel]
        if c.mpc.predict_neighbours:
            vj = view.vel[sel, 0]
            nbrs = np.column_stack([nbrs, vj * np.cos(view.heading[sel]), vj * np.sin(view.heading[sel])])
        x_ref = np.array([target[0], target[1], np.arctan2(target[1] - state[1], target[0] - state[0])])
        sol = mpc.solve(state, x_ref, np.array([v_r, w_r]), nbrs)
        self.diagnostics["mpc_solves"] += 1
        if sol.ok:
            v, w = sol.u[0]
        else:
            self.diagnostics["mpc_failures"] += 1
            v, w = v_r, w_r
        return float(v), float(w)

    # ------------------------------------------------------------------------------ act
    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.spec is None:
            raise RuntimeError("DeformPolicy.act() before reset(spec)")
        c, spec = self.config, self.spec
        t0 = time.perf_counter()
        view = TeamView.decode(spec, observations)
        dt = spec.dt
        # 1. perception: the shared obstacle memory from the depth cameras
        self.memory.observe(spec, view, self.t)
        clear, local_pts = local_obstacles(spec, view, self.memory, 1.5)
        t1 = time.perf_counter()
        self.timing["perception"].append(t1 - t0)

        # 2-3. width detection by the leader and formation selection
        old_form = self.selector.current
        anchor, heading, bias = self._formation_stage(view)
        t2 = time.perf_counter()
        self.timing["width"].append(t2 - t1)

        # 4. task assignment and leader remapping
        reason = "start" if self._need_assign else ""
        if self.selector.current != old_form:
            self.history.append(self.selector.current)
            self._need_assign, reason = True, "formation"
        if self.heading is not None and abs(_wrap(heading - self.heading)) > np.radians(c.assignment.heading_jump_deg):
            self._need_assign, reason = True, "heading"
        lv = view.vel[self.leader]
        if bias > c.assignment.stuck_bias and abs(lv[0]) < c.assignment.stuck_speed and abs(lv[1]) < c.assignment.stuck_turn:
            self._stuck_for += dt
            if self._stuck_for >= c.assignment.stuck_s:
                self._need_assign, self._stuck_for, reason = True, 0.0, "stuck"
        else:
            self._stuck_for = 0.0
        self.heading = heading
        offsets = self._offsets(self.selector.current, heading)  # per slot
        slot_goals = anchor + offsets
        if self._need_assign and not c.assignment.enabled:
            self._need_assign = False  # fixed slots: robot i keeps slot i
        if self._need_assign:
            self.perm = assign_slots(view.pos, slot_goals, c.assignment.metric)
            self.leader = leader_of(self.perm)
            self._need_assign = False
            self.diagnostics["assignments"] += 1
            self.assign_log.append((round(self.t, 1), reason))
        off_r = offsets[self.perm]  # per robot
        goals_r = slot_goals[self.perm]
        self._goals = goals_r
        t3 = time.perf_counter()
        self.timing["assignment"].append(t3 - t2)

        # 5-6. per robot: mode, reference, MPC
        g = c.goals
        out: dict[str, np.ndarray] = {}
        for i, agent in enumerate(view.agents):
            if self.avoid[i]:
                self.avoid[i] = clear[i] < g.d_exit
            else:
                self.avoid[i] = clear[i] < g.d_th_o
            state = np.array([view.pos[i, 0], view.pos[i, 1], view.heading[i]])
            if self.avoid[i]:
                self.diagnostics["avoid_steps"] += 1
                target = avoidance_goal(view.pos[i], local_pts[i], g.w_o1, g.w_o2, g.d_clear if g.d_clear is not None else g.d_th_o)
            else:
                target = consensus_reference(i, view.pos, off_r, goals_r[i])
            v_r, w_r = reference_input(state, target, c.control.x_th, c.control.v_max, c.control.w_max, c.control.form)
            v, w = self._control(i, view, state, target, v_r, w_r, local_pts[i])
            if c.mpc.guard and v > 0:
                v, w, blocked = self._guard(i, view, local_pts[i], v, w)
                self.diagnostics["guard_stops"] += int(blocked)
            out[agent] = spec.action_from_command(v, w)
        self.timing["mpc"].append(time.perf_counter() - t3)
        self.timing["total"].append(time.perf_counter() - t0)
        self.t += dt
        self._target = {
            "name": self.selector.current,
            "heading": float(heading),
            "positions": goals_r.copy(),
            "assignment": {a: int(self.perm[i]) for i, a in enumerate(view.agents)},
            "leader": view.agents[self.leader],
        }
        return out

    # ------------------------------------------------------------------------------ diagnostics
    def intended_formation(self) -> dict | None:
        """The current target: formation name, slot positions per robot, assignment, leader."""
        return self._target

    def formation_history(self) -> list[str]:
        """Names of the formations used, in order."""
        return list(self.history)

    def current_leader(self) -> str | None:
        return None if self._target is None else self._target["leader"]

    def stage_times(self) -> dict[str, float]:
        """Median compute time per stage, ms."""
        return {k: 1000.0 * float(np.median(v)) for k, v in self.timing.items() if v}
