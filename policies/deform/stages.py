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
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from deform_env.geometry import rotate
from deform_env.spec import TeamSpec

from ..common import ObstacleMemory, TeamView
from .config import DeformConfig
from .consensus import formation_bias
from .goals import refine_local_goal
from .mpc import UnicycleMPC, separating_half_plane
from .selection import FormationSelector
from .width import find_max_feasible_width

__all__ = ["ExpertState", "ShapeDecision", "ShapeStage", "Controller", "WidthSelection", "MPCController", "slot_offsets"]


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

    def command(
        self, i: int, view: TeamView, state: np.ndarray, target: np.ndarray, v_r: float, w_r: float, obstacle_pts: np.ndarray
    ) -> tuple[float, float]: ...


def slot_offsets(spec: TeamSpec, name: str, heading: float) -> np.ndarray:
    """Slot offsets ``(N, 2)`` of formation ``name``, relative to the slot centroid, turned to ``heading`` (m)."""
    slots = spec.library[name].slots
    return rotate(slots - slots.mean(axis=0), heading)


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
        if config.width.heading_from not in ("leader", "centroid"):
            raise ValueError(f"WidthConfig.heading_from must be 'leader' or 'centroid', got {config.width.heading_from!r}")
        self.config = config
        self.diagnostics: dict[str, int] = {}

    def reset(self, spec: TeamSpec, state: ExpertState) -> None:
        c = self.config.selection
        self.spec = spec
        self.selector = FormationSelector(spec.library, spec.library[state.formation].name, c.margin, c.expand_hold_s, c.converged_bias)
        self.width_log: list[float] = []
        self._avoid_clock = 0.0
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
        pts = memory.near(p_c, np.hypot(r_m, 2.0 * spec.lookahead) + 1.0)
        refine = None
        if c.goals.refine:
            g = c.goals
            refine = lambda p: refine_local_goal(p, memory.near(p, g.d_th_r + 1.0), g.w_r1, g.w_r2, g.d_th_r)  # noqa: E731
        det = find_max_feasible_width(p_c, p_g, pts, r_m, cap, c.width.i_max, c.width.w_th, np.radians(c.width.theta_th_deg), refine)
        self.width_log.append(det.width)
        anchor = view.goal.copy() if near_goal else det.refined_goal
        origin = p_c if c.width.heading_from == "leader" else view.pos.mean(axis=0)
        if state.heading is not None and (near_goal or np.hypot(*(det.refined_goal - origin)) < 0.3):
            heading = state.heading  # the last stretch: keep the orientation the team arrives in
        elif c.width.heading_from == "leader":
            heading = det.heading
        else:
            d = det.refined_goal - origin
            heading = float(np.arctan2(d[1], d[0]))
        bias = formation_bias(view.pos, slot_offsets(spec, self.selector.current, heading)[state.perm])
        if c.selection.reconfigure and not any(state.avoid):
            self.selector.update(det.width, bias, spec.dt)
        elif c.selection.reconfigure and c.selection.while_avoiding == "shrink_only":
            self.selector.update(det.width, bias, spec.dt, allow_expand=False)
        if c.selection.reconfigure and c.selection.avoid_shrink:
            self._shrink_in_avoidance(state)
        return ShapeDecision(self.selector.current, anchor, heading, bias)

    def _shrink_in_avoidance(self, state: ExpertState) -> None:
        """The released code's rule (``SelectionConfig.avoid_shrink``): every 2 s, if at least
        ``max(1, floor(0.2 N))`` robots are in avoidance mode, shrink by one formation type."""
        self._avoid_clock += self.spec.dt
        if self._avoid_clock < 2.0 - 1e-9:
            return
        self._avoid_clock = 0.0
        n = len(state.avoid)
        if int(np.sum(state.avoid)) >= max(1, math.floor(0.2 * n)):
            names = [f.name for f in self.spec.library.formations]
            k = names.index(self.spec.library[self.selector.current].name)
            if k + 1 < len(names):
                self.selector.current = names[k + 1]
                self.diagnostics["avoid_shrinks"] += 1


class MPCController:
    """The MPC of Eq. 8 per robot (:class:`~.mpc.UnicycleMPC`), with the hard half-plane rows
    of ``MPCConfig.hard_steps``; a failed solve falls back to ``MPCConfig.fallback`` (stand and
    turn, or the code's reference input).

    Solvers with K = 0, 1, 2, 3, 4, 6, 8 ... neighbour slots: each robot uses the smallest that
    holds every teammate within reach (the others cannot bind within the horizon); a solver's
    warm start carries over when a robot changes size.

    Args:
        config: the expert's parameters (its ``mpc`` part).

    Attributes:
        mpcs: per robot, ``{K: solver}``; diagnostics: ``mpc_solves``, ``mpc_failures``.
    """

    def __init__(self, config: DeformConfig) -> None:
        self.config = config
        self.diagnostics = {"mpc_solves": 0, "mpc_failures": 0}

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        c = self.config.mpc
        n = spec.num_robots
        if c.fallback not in ("stop_turn", "reference"):
            raise ValueError(f"MPCConfig.fallback must be 'stop_turn' or 'reference', got {c.fallback!r}")
        self.reach = (2.0 if c.reach_both else 1.0) * c.v_max * c.horizon * c.dt + c.d_safe
        k = min(n - 1, c.max_neighbours)
        self.k_ladder = sorted({kk for kk in (0, 1, 2, 3, 4, 6, 8) if kk < k} | {k})
        self.mpcs = [{kk: UnicycleMPC(c, kk) for kk in self.k_ladder} for _ in range(n)]
        self._last_k = [self.k_ladder[-1]] * n
        self.diagnostics = {"mpc_solves": 0, "mpc_failures": 0}

    def command(
        self, i: int, view: TeamView, state: np.ndarray, target: np.ndarray, v_r: float, w_r: float, obstacle_pts: np.ndarray
    ) -> tuple[float, float]:
        """Robot i towards ``target`` (m) with reference input ``(v_r, w_r)`` (m/s, rad/s).
        ``obstacle_pts`` are not used: Eq. 8 has no obstacle term.  Returns ``(v, w)``."""
        c = self.config.mpc
        d = np.linalg.norm(view.pos - view.pos[i], axis=1)
        order = [j for j in np.argsort(d, kind="stable") if j != i and d[j] <= self.reach]
        kk = next((x for x in self.k_ladder if x >= len(order)), self.k_ladder[-1])
        mpc = self.mpcs[i][kk]
        if self._last_k[i] != kk:
            mpc.take_warm_start(self.mpcs[i][self._last_k[i]])
            self._last_k[i] = kk
        sel = order[:kk]
        nbrs = view.pos[sel]
        if c.predict_neighbours:
            vj = view.vel[sel, 0]
            nbrs = np.column_stack([nbrs, vj * np.cos(view.heading[sel]), vj * np.sin(view.heading[sel])])
        x_ref = np.array([target[0], target[1], np.arctan2(target[1] - state[1], target[0] - state[0])])
        planes = None
        if c.hard_steps > 0 and len(sel):
            planes = np.array([separating_half_plane(view.pos[i], view.pos[j], c.d_safe, c.hard_margin) for j in sel])
        sol = mpc.solve(state, x_ref, np.array([v_r, w_r]), nbrs, planes)
        self.diagnostics["mpc_solves"] += 1
        if sol.ok:
            v, w = sol.u[0]
        else:
            self.diagnostics["mpc_failures"] += 1
            v, w = (0.0, w_r) if c.fallback == "stop_turn" else (v_r, w_r)
        return float(v), float(w)
