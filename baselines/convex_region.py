"""Alonso-Mora-style template selection in a convex obstacle-free region (registry key
``convex-region``).

After Alonso-Mora, Baker and Rus (IJRR 2017; our reading in ``docs/baselines.md``), in 2-D
with the formation's heading fixed to the path direction:

1. **Convex region** (:func:`grow_convex_region`): around a seed point — the team's mean
   look-ahead point — obstacle points (the team's depth-camera memory and lidar hits) are taken
   in order of their distance in an ellipse metric stretched along the path (``stretch``), and
   each point not yet cut off adds the half-plane tangent to that ellipse through it (IRIS's
   separating-plane step with a fixed ellipse), inside a box of half-size ``box`` m.  The
   result is a convex polygon ``A x <= b`` that contains the seed and no obstacle point.
2. **Template fit** (:func:`fit_template`): for each formation of the library, widest first,
   one linear programme (``scipy.optimize.linprog``, HiGHS) over the formation's centre ``c``:
   every robot disk of radius ``radius + margin`` at ``c + R(heading) o_j`` inside the polygon,
   minimising the L1 distance of ``c`` to the seed.  The first feasible template is chosen —
   "the largest formation that fits".  Shrinking is immediate, expanding waits until the wider
   template has fitted for ``expand_hold_s`` (the same hysteresis as the expert, so the two
   selection rules are compared on equal terms).
3. The chosen template at the LP's centre is handed to the expert's later stages, reused, not
   copied: :class:`ConvexRegionPolicy` is :class:`deform_policies.deform.DeformPolicy` with its
   shape stage replaced by :class:`ConvexRegionStage` (a public constructor argument), so the
   optimal-transport assignment, consensus reference, MPC and avoidance mode are the expert's.

Tuning (ours): replanning every 0.5 s, a 3 m box, stretch 2, margin 0.1 m.  If no template fits
(the region is too small), the narrowest one is placed at the seed and the miss is counted in
``diagnostics["no_fit"]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from deform_env.geometry import rotate
from deform_env.spec import TeamSpec
from deform_policies.common import TeamView, local_obstacles, path_direction
from deform_policies.deform import DeformConfig, DeformPolicy, ExpertState, ShapeDecision, slot_offsets
from deform_policies.deform.consensus import formation_bias

__all__ = ["ConvexRegionConfig", "grow_convex_region", "fit_template", "ConvexRegionStage", "ConvexRegionPolicy"]


@dataclass(frozen=True)
class ConvexRegionConfig:
    """Attributes:
    box: half-size of the bounding box around the seed, m.
    stretch: ellipse semi-axis along the path / across it.
    margin: clearance added to the robot radius in the fit, m.
    replan_s: the region and the fit are recomputed this often, s.
    max_shift: the formation centre may move at most this far from the seed (per axis), m.
    expand_hold_s: a wider template must fit this long before the team expands, s.
    """

    box: float = 3.0
    stretch: float = 2.0
    margin: float = 0.1
    replan_s: float = 0.5
    max_shift: float = 0.3
    expand_hold_s: float = 2.0


def grow_convex_region(seed: np.ndarray, points: np.ndarray, heading: float, box: float = 3.0, stretch: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """A convex polygon ``{x : A x <= b}`` around ``seed (2,)`` free of ``points (M, 2)``.

    Returns:
        ``A (K, 2)`` unit normals and ``b (K,)``, m.
    """
    seed = np.asarray(seed, float)
    u = np.array([np.cos(heading), np.sin(heading)])
    n = np.array([-u[1], u[0]])
    planes_a = [u, -u, n, -n]
    planes_b = [u @ seed + box, -u @ seed + box, n @ seed + box, -n @ seed + box]
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts):
        rel = pts - seed
        along, across = rel @ u, rel @ n
        metric = np.hypot(along / stretch, across)
        keep = np.ones(len(pts), bool)
        for k in np.argsort(metric, kind="stable"):
            if not keep[k] or metric[k] < 1e-9:
                continue
            # normal of the ellipse's tangent at the point: E^-2 (p - seed) in (u, n) coordinates
            normal = (along[k] / stretch**2) * u + across[k] * n
            normal /= np.hypot(*normal)
            off = float(normal @ pts[k])
            planes_a.append(normal)
            planes_b.append(off)
            keep &= pts @ normal < off - 1e-9
    return np.array(planes_a), np.array(planes_b)


def fit_template(a: np.ndarray, b: np.ndarray, offsets: np.ndarray, seed: np.ndarray, clearance: float, max_shift: float = 0.3) -> np.ndarray | None:
    """The centre ``c (2,)`` closest (L1) to ``seed``, at most ``max_shift`` m from it per axis,
    with every disk ``c + offsets[j]`` of radius ``clearance`` inside ``A x <= b``; None if
    there is none (one LP).  The shift bound keeps the formation where the team is going: a
    template that fits only well behind the seed does not count as fitting."""
    k, m = len(a), len(offsets)
    # variables: cx, cy, tx, ty ; min tx + ty
    rows = [np.column_stack([np.repeat(a, m, axis=0), np.zeros((k * m, 2))])]
    rhs = [np.repeat(b, m) - clearance - (a @ offsets.T).ravel()]
    eye = np.eye(2)
    rows.append(np.hstack([eye, -eye]))
    rhs.append(seed)
    rows.append(np.hstack([-eye, -eye]))
    rhs.append(-seed)
    res = linprog(np.array([0.0, 0.0, 1.0, 1.0]), A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=[(None, None)] * 2 + [(0, max_shift)] * 2, method="highs")
    return res.x[:2] if res.status == 0 else None


class ConvexRegionStage:
    """The expert's shape stage replaced by the convex-region template fit (see the module
    docstring), with its own expansion hysteresis.

    Args:
        region: the convex-region parameters.

    Attributes:
        formation: the current template's name.
        diagnostics: ``no_fit`` (replans where no template fitted), ``region_planes`` (the last
            region's half-planes).
    """

    def __init__(self, region: ConvexRegionConfig = ConvexRegionConfig()) -> None:
        self.region = region
        self.diagnostics = {"no_fit": 0, "region_planes": 0}

    def reset(self, spec: TeamSpec, state: ExpertState) -> None:
        self.spec = spec
        self.formation = state.formation
        self._fit_t = -np.inf
        self._anchor: np.ndarray | None = None
        self._wider_for = 0.0
        self.diagnostics = {"no_fit": 0, "region_planes": 0}

    def _choose(self, view: TeamView, state: ExpertState, seed: np.ndarray, heading: float) -> tuple[str, np.ndarray]:
        spec, r = self.spec, self.region
        _, per_robot = local_obstacles(spec, view, state.memory, r.box * 1.5)
        pts = np.vstack([p.reshape(-1, 2) for p in per_robot] + [state.memory.near(seed, r.box * 1.5).reshape(-1, 2)])
        a, b = grow_convex_region(seed, pts, heading, r.box, r.stretch)
        self.diagnostics["region_planes"] = len(a)
        for f in spec.library.formations:
            offs = rotate(f.slots - f.slots.mean(axis=0), heading)
            c = fit_template(a, b, offs, seed, spec.radius + r.margin, r.max_shift)
            if c is not None:
                return f.name, c
        self.diagnostics["no_fit"] += 1
        return spec.library.formations[-1].name, seed.copy()

    def decide(self, view: TeamView, state: ExpertState) -> ShapeDecision:
        spec, r = self.spec, self.region
        lib = spec.library
        near_goal, ahead, heading = path_direction(view, spec.lookahead, state.heading)
        if state.t - self._fit_t >= r.replan_s - 1e-9 or self._anchor is None:
            self._fit_t = state.t
            name, c = self._choose(view, state, view.goal if near_goal else ahead, heading)
            order = [f.name for f in lib.formations]
            cur = order.index(self.formation)
            new = order.index(name)
            if new > cur:  # narrower: at once
                self.formation, self._wider_for = name, 0.0
            elif new < cur:  # wider: after it has fitted for expand_hold_s, one shape at a time
                self._wider_for += r.replan_s
                if self._wider_for >= r.expand_hold_s - 1e-9:
                    self.formation, self._wider_for = order[cur - 1], 0.0
            else:
                self._wider_for = 0.0
            if self.formation != name:  # re-fit the kept template for its centre
                f = lib[self.formation]
                a, b = grow_convex_region(view.goal if near_goal else ahead, state.memory.near(ahead, r.box * 1.5), heading, r.box, r.stretch)
                c = fit_template(a, b, rotate(f.slots - f.slots.mean(axis=0), heading), view.goal if near_goal else ahead, spec.radius + r.margin, r.max_shift)
                c = ahead.copy() if c is None else c
            self._anchor = c
        bias = formation_bias(view.pos, slot_offsets(spec, self.formation, heading)[state.perm])
        return ShapeDecision(self.formation, self._anchor, heading, bias)


class ConvexRegionPolicy(DeformPolicy):
    """Template selection by convex-region fit, tracked by the expert's assignment, consensus and MPC.

    The expert with its shape stage replaced by :class:`ConvexRegionStage`; nothing of the
    expert is overridden.

    Args:
        region: the convex-region parameters.
        config: the expert stages reused (default Table I).
        target_formation: form and hold this formation (Table II mode; the fit is not used).
    """

    def __init__(self, region: ConvexRegionConfig = ConvexRegionConfig(), config: DeformConfig | None = None, target_formation: str | None = None) -> None:
        super().__init__(config, target_formation, shape_stage=ConvexRegionStage(region))
        self.region = region
