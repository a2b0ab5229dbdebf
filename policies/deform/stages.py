"""The expert's replaceable stages: shape selection and the per-robot controller.

:class:`~deform_policies.deform.DeformPolicy` runs the paper's pipeline each step and calls two
stage objects, which a caller may replace through its constructor (``shape_stage=``,
``controller=``) — this is how the baselines reuse the rest of the pipeline:

=======================  ======================================================================
stage                    contract
=======================  ======================================================================
shape stage              ``reset(spec, state)``; ``decide(view, state) -> ShapeDecision``: which
                         formation, where its centroid goes, its heading and the current
                         formation error.  Default :class:`WidthSelection` (Algorithm 1, Eqs.
                         3-4, selection with hysteresis).  Called while navigating only (a
                         commanded ``target_formation`` is held by the policy itself).
controller               ``reset(spec, seed)``; ``command(i, view, state, target, v_r, w_r,
                         obstacle_pts) -> (v, w)``; ``diagnostics``: counters of what ran.
                         Default :class:`MPCController` (Eq. 8).
=======================  ======================================================================

Both read the team's shared state, :class:`ExpertState`, and never write it.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import weakref
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from deform_env.geometry import rotate
from deform_env.spec import TeamSpec

from ..common import ObstacleMemory, TeamView
from .config import DeformConfig
from .consensus import formation_bias
from .goals import SOLVERS, refine_local_goal
from .mpc import UnicycleMPC, separating_half_plane
from .selection import FormationSelector, NarrowTrail
from .width import find_max_feasible_width

__all__ = ["ExpertState", "ShapeDecision", "ShapeStage", "Controller", "WidthSelection", "MPCController", "slot_offsets", "centroid_heading"]


@dataclass
class ExpertState:
    """What the expert's stages may read each step (the policy updates it).

    Attributes:
        spec: the team spec.
        memory: the team's shared obstacle memory.
        formation: name of the current formation.
        perm: ``(N,)`` robot i holds slot ``perm[i]``.
        leader: index of the robot in slot 0.
        heading: the formation heading of the last step (None before the first), rad.
        avoid: ``(N,)`` robots in obstacle-avoidance mode (last step's modes), bool.
        t: time since the episode began, s.
    """

    spec: TeamSpec
    memory: ObstacleMemory
    formation: str
    perm: np.ndarray
    leader: int
    heading: float | None
    avoid: np.ndarray
    t: float


@dataclass(frozen=True)
class ShapeDecision:
    """A shape stage's answer: ``formation`` name, ``anchor (2,)`` where its slot centroid goes
    (m), ``heading`` (rad) and ``bias``, the current formation error (m, the code's FRMBias)."""

    formation: str
    anchor: np.ndarray
    heading: float
    bias: float


class ShapeStage(Protocol):
    """Chooses the formation and where it goes (see the module docstring)."""

    diagnostics: dict[str, int]

    def reset(self, spec: TeamSpec, state: ExpertState) -> None: ...

    def decide(self, view: TeamView, state: ExpertState) -> ShapeDecision: ...


class Controller(Protocol):
    """Turns a robot's reference into its command (see the module docstring)."""

    diagnostics: dict[str, int]

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None: ...

    def command(self, i: int, view: TeamView, state: np.ndarray, target: np.ndarray, v_r: float, w_r: float, obstacle_pts: np.ndarray) -> tuple[float, float]: ...


def slot_offsets(spec: TeamSpec, name: str, heading: float) -> np.ndarray:
    """Slot offsets ``(N, 2)`` of formation ``name``, relative to the slot centroid, turned to ``heading`` (m)."""
    slots = spec.library[name].slots
    return rotate(slots - slots.mean(axis=0), heading)


def centroid_heading(centroid: np.ndarray, refined_goal: np.ndarray, lookahead_mean: np.ndarray) -> float:
    """theta* from the team's centroid (``WidthConfig.heading_from="centroid"``, ours), rad.

    The direction from the centroid ``(2,)`` to the leader's refined goal ``(2,)`` (Algorithm 1's
    p_ig,r), unless that points back down the path — away from the team's mean look-ahead point
    ``(2,)`` — which happens when the leader is behind the centroid: a formation turned to face
    it would put its front (slot 0, the leader's) at the rear and hold itself there (12 robots in
    ``corridor``); then the direction from the centroid to the mean look-ahead point.
    """
    d = np.asarray(refined_goal, float) - centroid
    ahead = np.asarray(lookahead_mean, float) - centroid
    if float(d @ ahead) < 0.0:
        return float(np.arctan2(ahead[1], ahead[0]))
    return float(np.arctan2(d[1], d[0]))


class WidthSelection:
    """DEFORM's shape stage: the leader's width detection (Algorithm 1 with the width check of
    Eq. 3 and the refined goal of Eq. 4) on its look-ahead point, then formation selection with
    hysteresis (:class:`~.selection.FormationSelector`).

    Args:
        config: the expert's parameters (its ``width``, ``goals`` and ``selection`` parts).

    Attributes:
        selector: the formation selector; width_log: every detected width w_c*, m.
    """

    def __init__(self, config: DeformConfig) -> None:
        if config.selection.while_avoiding not in ("shrink_only", "frozen"):
            raise ValueError(f"SelectionConfig.while_avoiding must be 'shrink_only' or 'frozen', got {config.selection.while_avoiding!r}")
        if config.width.heading_from not in ("leader", "centroid", "code"):
            raise ValueError(f"WidthConfig.heading_from must be 'leader', 'centroid' or 'code', got {config.width.heading_from!r}")
        if config.selection.expand_from not in ("leader", "team"):
            raise ValueError(f"SelectionConfig.expand_from must be 'leader' or 'team', got {config.selection.expand_from!r}")
        if config.goals.solver not in SOLVERS:
            raise ValueError(f"GoalConfig.solver must be one of {', '.join(SOLVERS)}, got {config.goals.solver!r}")
        self.config = config
        self.diagnostics: dict[str, int] = {}

    def reset(self, spec: TeamSpec, state: ExpertState) -> None:
        c = self.config.selection
        self.spec = spec
        self.selector = FormationSelector(spec.library, spec.library[state.formation].name, c.margin, c.expand_hold_s, c.converged_bias)
        self.width_log: list[float] = []
        self.trail = NarrowTrail(spec.library.gap) if c.tail_clear else None
        self._avoid_clock = 0.0
        self._avoided = np.zeros(spec.num_robots, bool)
        self.diagnostics = {"avoid_shrinks": 0} if c.avoid_shrink else {}

    def decide(self, view: TeamView, state: ExpertState) -> ShapeDecision:
        c, spec = self.config, self.spec
        lib = spec.library
        li = state.leader
        p_c, p_g = view.pos[li], view.lookahead[li]
        near_goal = np.linalg.norm(view.goal - p_g) < 1e-3
        widest = lib.widest.width
        current_w = lib[self.selector.current].width
        r_m = current_w + lib.gap if c.width.region_from_current else widest + c.selection.margin + c.width.region_extra
        cap = r_m / 2 if c.width.per_side_cap else widest
        memory = state.memory
        pts = self._width_points(memory, p_c, r_m)
        refine = None
        if c.goals.refine:
            g = c.goals
            refine = lambda p: refine_local_goal(p, memory.near(p, g.d_th_r + 1.0), g.w_r1, g.w_r2, g.d_th_r, g.solver)  # noqa: E731
        det = find_max_feasible_width(p_c, p_g, pts, r_m, cap, c.width.i_max, c.width.w_th, np.radians(c.width.theta_th_deg), refine)
        self.width_log.append(det.width)
        anchor = view.goal.copy() if near_goal else det.refined_goal
        origin = p_c if c.width.heading_from == "leader" else view.pos.mean(axis=0)
        if state.heading is not None and (near_goal or np.hypot(*(det.refined_goal - origin)) < 0.3):
            heading = state.heading  # the last stretch: keep the orientation the team arrives in
        elif c.width.heading_from == "leader":
            heading = det.heading
        elif c.width.heading_from == "code":
            heading = float(np.arctan2(*(p_g - origin)[::-1]))
        else:
            heading = centroid_heading(origin, det.refined_goal, view.lookahead.mean(axis=0))
        bias = formation_bias(view.pos, slot_offsets(spec, self.selector.current, heading)[state.perm])
        expand_width = None
        if self.trail is not None:
            self.trail.add(p_c, p_g, det.width)
            expand_width = self.trail.under(view.pos)
        if c.selection.expand_from == "team":
            team = min([det.width, *(self._own_width(view, memory, i, r_m, cap) for i in range(len(view.pos)) if i != li)])
            expand_width = team if expand_width is None else min(expand_width, team)
        if c.selection.reconfigure and not any(state.avoid):
            self.selector.update(det.width, bias, spec.dt, expand_width=expand_width)
        elif c.selection.reconfigure and c.selection.while_avoiding == "shrink_only":
            self.selector.update(det.width, bias, spec.dt, allow_expand=False)
        if c.selection.reconfigure and c.selection.avoid_shrink:
            self._shrink_in_avoidance(state)
        return ShapeDecision(self.selector.current, anchor, heading, bias)

    def _own_width(self, view: TeamView, memory: ObstacleMemory, i: int, r_m: float, cap: float) -> float:
        """Robot i's own width check (Eq. 3, once, no refinement) on its look-ahead point, m:
        what each robot publishes for the released code's expansion rule
        (``SelectionConfig.expand_from="team"``)."""
        c = self.config.width
        p, g = view.pos[i], view.lookahead[i]
        return find_max_feasible_width(p, g, self._width_points(memory, p, r_m), r_m, cap, 1, c.w_th, np.radians(c.theta_th_deg)).width

    def _width_points(self, memory: ObstacleMemory, p: np.ndarray, r_m: float) -> np.ndarray:
        """The remembered obstacle points a width check from ``p`` with region ``r_m`` (m) can meet."""
        return memory.near(p, np.hypot(r_m, 2.0 * self.spec.lookahead) + 1.0)

    def _shrink_in_avoidance(self, state: ExpertState) -> None:
        """The released code's rule (``SelectionConfig.avoid_shrink``): every 2 s, if at least
        ``max(1, floor(0.2 N))`` robots were in avoidance mode during those 2 s, shrink by one
        formation type (the code's threshold is ``floor(0.2 N)``, 0 for N < 5, so there the
        team shrank every 2 s whatever happened: the bug is left out)."""
        self._avoided |= state.avoid
        self._avoid_clock += self.spec.dt
        if self._avoid_clock < 2.0 - 1e-9:
            return
        self._avoid_clock = 0.0
        n = len(state.avoid)
        count, self._avoided = int(np.sum(self._avoided)), np.zeros(n, bool)
        if count >= max(1, math.floor(0.2 * n)):
            names = [f.name for f in self.spec.library.formations]
            k = names.index(self.spec.library[self.selector.current].name)
            if k + 1 < len(names):
                self.selector.current = names[k + 1]
                self.diagnostics["avoid_shrinks"] += 1


#: steps a robot's solver stays larger than it needs before it shrinks (:meth:`MPCController._slot`)
_SHRINK_STEPS = 10


class MPCController:
    """The MPC of Eq. 8 per robot (:class:`~.mpc.UnicycleMPC`), with the hard half-plane rows
    of ``MPCConfig.hard_steps``; a failed solve falls back to ``MPCConfig.fallback`` (stand and
    turn, or the code's reference input).

    Solvers with K = 0, 1, 2, 3, 4, 6, 8 ... neighbour slots: each robot uses the smallest that
    holds every teammate whose rows can bind within the horizon (:meth:`neighbours`; the others
    cannot change the solution); a solver's warm start carries over when a robot changes size.

    With ``MPCConfig.workers`` > 1 the robots' problems of one step are solved in that many
    processes (this one and ``workers - 1`` helpers; robot i in process ``i % workers``), through
    :meth:`command_many`.  Each robot's solver and warm start live in one process for the whole
    episode, so the commands are the same, bit for bit, as with one process.

    Args:
        config: the expert's parameters (its ``mpc`` part).

    Attributes:
        mpcs: per robot, ``{K: solver}``; diagnostics: ``mpc_solves``, ``mpc_failures``.
    """

    def __init__(self, config: DeformConfig) -> None:
        self.config = config
        self.diagnostics = {"mpc_solves": 0, "mpc_failures": 0, "mpc_capped": 0}
        self._pool: _SolverPool | None = None

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        c = self.config.mpc
        n = spec.num_robots
        if c.fallback not in ("stop_turn", "reference"):
            raise ValueError(f"MPCConfig.fallback must be 'stop_turn' or 'reference', got {c.fallback!r}")
        if int(c.workers) < 1:
            raise ValueError(f"MPCConfig.workers must be at least 1, got {c.workers!r}")
        self.reach = c.v_max * c.horizon * c.dt + c.d_safe
        k = min(n - 1, c.max_neighbours)
        self.k_ladder = sorted({kk for kk in (0, 1, 2, 3, 4, 6, 8) if kk < k} | {k})
        self.mpcs = [{kk: UnicycleMPC(c, kk) for kk in self.k_ladder} for _ in range(n)]
        self._last_k = [self.k_ladder[-1]] * n
        self._slots: list[list[int]] = [[-1] * self.k_ladder[-1] for _ in range(n)]
        self._small_for = [0] * n
        self.diagnostics = {"mpc_solves": 0, "mpc_failures": 0, "mpc_capped": 0}
        if c.workers > 1 and n > 1:
            if self._pool is None:
                self._pool = _SolverPool(self.config, c.workers - 1)
            self._pool.reset(spec, seed)

    def neighbours(self, i: int, view: TeamView) -> list[int]:
        """The teammates whose rows of Eq. 8f (or hard half-planes) can bind for robot i within
        the horizon, nearest first.

        With ``MPCConfig.reach_predicts`` (ours): robot i is within ``v_max t`` of where it is
        after t seconds (the model's input bound), and neighbour j's row of step m is written
        against its prediction ``p_j + t_m v_j`` (``predict_neighbours``; v_j = 0 otherwise), so
        the row can bind only if ``|p_i - p_j - t_m v_j| - v_max t_m < d_safe`` for some step m;
        a hard half-plane ``a . p >= b`` only if ``a . p_i - b < v_max hard_steps dt``.  Leaving
        out the rest does not change the problem's solution.  Otherwise (the paper's reading) the
        static reach ``|p_i - p_j| <= v_max M dt + d_safe``, which misses a neighbour that
        approaches from farther.
        """
        c = self.config.mpc
        d = np.hypot(*(view.pos - view.pos[i]).T)
        if not c.reach_predicts:
            can = d <= self.reach
        else:
            t = c.dt * np.arange(1, c.horizon + 1)
            vel = np.zeros_like(view.pos)
            if c.predict_neighbours:
                vel = view.vel[:, :1] * np.column_stack([np.cos(view.heading), np.sin(view.heading)])
            rel = view.pos[None] + t[:, None, None] * vel[None] - view.pos[i]
            can = (np.hypot(rel[..., 0], rel[..., 1]) - c.v_max * t[:, None]).min(axis=0) < c.d_safe
            if c.hard_steps > 0:  # a . p_i - b = (d - min(d_safe + 2 margin, d)) / 2
                can |= 0.5 * (d - np.minimum(c.d_safe + 2.0 * c.hard_margin, d)) < c.v_max * c.hard_steps * c.dt
        return [int(j) for j in np.argsort(d, kind="stable") if j != i and can[j]]

    def command(self, i: int, view: TeamView, state: np.ndarray, target: np.ndarray, v_r: float, w_r: float, obstacle_pts: np.ndarray | None) -> tuple[float, float]:
        """Robot i towards ``target`` (m) with reference input ``(v_r, w_r)`` (m/s, rad/s).
        ``obstacle_pts`` are not used: Eq. 8 has no obstacle term.  Returns ``(v, w)``."""
        c = self.config.mpc
        mpc, slots = self._slot(i, self.neighbours(i, view)[: self.k_ladder[-1]])
        used = [k for k, j in enumerate(slots) if j >= 0]
        sel = [slots[k] for k in used]
        nbrs = np.zeros((len(slots), 4))
        nbrs[:, :2] = state[:2] + 100.0  # an empty slot: parked far away, as in the solver
        nbrs[used, :2] = view.pos[sel]
        if c.predict_neighbours:
            vj = view.vel[sel, 0]
            nbrs[used, 2:] = np.column_stack([vj * np.cos(view.heading[sel]), vj * np.sin(view.heading[sel])])
        x_ref = np.array([target[0], target[1], np.arctan2(target[1] - state[1], target[0] - state[0])])
        planes = None
        if c.hard_steps > 0 and len(slots):
            planes = np.zeros((len(slots), 3))
            planes[:, 0], planes[:, 2] = 1.0, state[0] - 100.0  # inactive
            for k, j in zip(used, sel):
                planes[k] = separating_half_plane(view.pos[i], view.pos[j], c.d_safe, c.hard_margin)
        sol = mpc.solve(state, x_ref, np.array([v_r, w_r]), nbrs, planes)
        self.diagnostics["mpc_solves"] += 1
        self.diagnostics["mpc_capped"] += int(sol.capped)
        if sol.ok:
            v, w = sol.u[0]
        else:
            self.diagnostics["mpc_failures"] += 1
            v, w = (0.0, w_r) if c.fallback == "stop_turn" else (v_r, w_r)
        return float(v), float(w)

    def _slot(self, i: int, near: list[int]) -> tuple[UnicycleMPC, list[int]]:
        """Robot i's solver for this step and its slots (a teammate's index, or -1: empty).

        A teammate keeps its slot while it stays among ``near``, so the solver's warm start
        (primal, and with IPOPT dual) stays its own; a newcomer takes a free slot, and the solver grows to
        the next size of ``k_ladder`` when none is free; it shrinks to the smallest size that
        holds its teammates once that has sufficed for ``_SHRINK_STEPS`` steps."""
        old, k_old = self._slots[i], self._last_k[i]
        now = set(near)
        slots = [j if j in now else -1 for j in old]
        for j in near:
            if j not in slots:
                if -1 in slots:
                    slots[slots.index(-1)] = j
                else:
                    slots.append(j)
        held = sum(j >= 0 for j in slots)
        fit = next(x for x in self.k_ladder if x >= held)
        if len(slots) > k_old:  # grow at once
            kk, self._small_for[i] = next(x for x in self.k_ladder if x >= len(slots)), 0
        elif fit < k_old:
            self._small_for[i] += 1
            kk = fit if self._small_for[i] >= _SHRINK_STEPS else k_old
        else:
            kk, self._small_for[i] = k_old, 0
        if kk < len(slots):  # shrink: compact the held slots
            slots, self._small_for[i] = [j for j in slots if j >= 0], 0
        slots += [-1] * (kk - len(slots))
        mpc = self.mpcs[i][kk]
        if kk != k_old or slots != old:
            mpc.take_warm_start(self.mpcs[i][k_old], [old.index(j) if j >= 0 and j in old else -1 for j in slots])
        self._last_k[i] = kk
        self._slots[i] = slots
        return mpc, slots

    def command_many(self, view: TeamView, jobs: list[tuple[int, np.ndarray, np.ndarray, float, float]]) -> list[tuple[float, float]]:
        """:meth:`command` for several robots of one step: ``jobs`` holds ``(i, state, target,
        v_r, w_r)``; the commands come back in the same order.  With ``workers`` > 1 the robots
        of the helper processes are solved there while this process solves its own."""
        if self._pool is None or len(jobs) < 2:
            return [self.command(i, view, s, tg, vr, wr, None) for i, s, tg, vr, wr in jobs]
        w = self.config.mpc.workers
        slim = replace(view, lidar=view.lidar[:, :0], depth=view.depth[:, :0])
        shares = [[job for job in jobs if job[0] % w == k] for k in range(w)]
        self._pool.send(slim, shares[1:])
        out = {job[0]: self.command(job[0], view, job[1], job[2], job[3], job[4], None) for job in shares[0]}
        for cmds, diag in self._pool.receive():
            out.update(cmds)
            for key, val in diag.items():
                self.diagnostics[key] += val
        return [out[job[0]] for job in jobs]

    def close(self) -> None:
        """Stop the helper processes (also done when the controller is garbage-collected)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None


def _serve(conn, config: DeformConfig) -> None:
    """A helper process of :class:`MPCController`: solves the robots it is sent."""
    ctl = MPCController(replace(config, mpc=replace(config.mpc, workers=1)))
    while True:
        msg = conn.recv()
        if msg[0] == "reset":
            ctl.reset(msg[1], msg[2])
            conn.send(None)
        elif msg[0] == "solve":
            view, jobs = msg[1], msg[2]
            before = dict(ctl.diagnostics)
            cmds = {i: ctl.command(i, view, s, tg, vr, wr, None) for i, s, tg, vr, wr in jobs}
            conn.send((cmds, {k: ctl.diagnostics[k] - before[k] for k in before}))
        else:
            conn.close()
            return


class _SolverPool:
    """``count`` forked helper processes, one pipe each (see :class:`MPCController`)."""

    def __init__(self, config: DeformConfig, count: int) -> None:
        ctx = mp.get_context("fork")
        self.conns, self.procs = [], []
        for _ in range(count):
            parent, child = ctx.Pipe()
            try:
                proc = ctx.Process(target=_serve, args=(child, config), daemon=True)
                proc.start()
            except AssertionError as e:  # a daemonic worker (e.g. a multiprocessing.Pool's)
                raise RuntimeError(f"MPCConfig.workers > 1 needs a process that may start children: {e}") from None
            child.close()
            self.conns.append(parent)
            self.procs.append(proc)
        self._finalizer = weakref.finalize(self, _SolverPool._stop, self.conns, self.procs)

    def reset(self, spec: TeamSpec, seed: int | None) -> None:
        for conn in self.conns:
            conn.send(("reset", spec, seed))
        for conn in self.conns:
            conn.recv()

    def send(self, view: TeamView, shares: list[list[tuple]]) -> None:
        for conn, jobs in zip(self.conns, shares):
            conn.send(("solve", view, jobs))

    def receive(self) -> list[tuple[dict, dict]]:
        return [conn.recv() for conn in self.conns]

    def close(self) -> None:
        self._finalizer()

    @staticmethod
    def _stop(conns: list, procs: list) -> None:
        for conn in conns:
            try:
                conn.send(("close",))
                conn.close()
            except (OSError, BrokenPipeError):
                pass
        for proc in procs:
            proc.join(timeout=2.0)
            if proc.is_alive():
                proc.terminate()
