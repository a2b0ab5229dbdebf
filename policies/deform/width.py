"""Width check (Eq. 3) and the width-detection loop (Algorithm 1).

Geometry.  The middle line runs from the robot's position ``p_c`` towards its local goal
``p_g`` (unit direction ``u``, left normal ``n``).  The local region is the rectangle of length
``R_n = |p_g - p_c|`` ahead of the robot and width ``R_m`` centred on the line; the local
obstacles are the remembered obstacle points inside it.  The memory is filled only by the depth
cameras, so "region intersected with the camera's field of view" holds over time: a point is
used if some camera has seen it recently (:mod:`deform_policies.common`), not only if it is in the leader's
field of view at this very step, which would forget the walls beside a robot.  Eq. 3
places one line on each side, parallel to the middle line, as far out as possible without
crossing an obstacle point, each at most ``cap`` from the middle line:

    max (b_left + b_right)^2  s.t.  b_left <= l_q (left points), b_right <= -l_q (right points),
                                    0 <= b_left, b_right <= cap

where ``l_q = (q - p_c) . n`` is a point's signed lateral offset.  (The paper writes the lines as
``a^T y + b = 0`` with an unnormalised ``a``; dividing by ``|a|`` gives these offsets, and its
width formula ``|b1 + b2| / |a|`` is the typo the released code fixes to ``|b1 - b2| / |a|``.)
Each variable sits in its own box, so the optimum is separable — the closed form
:func:`width_check` — and :func:`width_check_casadi` solves the same problem with IPOPT (a test
shows both agree).  The free band's middle gives the shifted local goal ``p_ig,w``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from deform_env.geometry import wrap_angle

__all__ = ["WidthResult", "width_check", "width_check_casadi", "find_max_feasible_width", "WidthDetection"]


@dataclass(frozen=True)
class WidthResult:
    """Result of one width check.

    Attributes:
        width: the maximum obstacle-free width w_c, m.
        left: free distance to the left of the middle line, m.
        right: free distance to the right, m.
        shifted_goal: the local goal moved to the middle of the free band (p_ig,w).
    """

    width: float
    left: float
    right: float
    shifted_goal: np.ndarray


def _frame(p_c: np.ndarray, p_g: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    d = np.asarray(p_g, float) - np.asarray(p_c, float)
    length = float(np.hypot(*d))
    u = d / length if length > 1e-9 else np.array([1.0, 0.0])
    return u, np.array([-u[1], u[0]]), length


def _local_offsets(p_c, p_g, points, region_width) -> tuple[np.ndarray, np.ndarray, float]:
    u, n, length = _frame(p_c, p_g)
    q = np.asarray(points, float).reshape(-1, 2) - np.asarray(p_c, float)
    s, lat = q @ u, q @ n
    inside = (s >= 0.0) & (s <= length) & (np.abs(lat) <= 0.5 * region_width)
    return lat[inside], n, length


def width_check(p_c: np.ndarray, p_g: np.ndarray, points: np.ndarray, region_width: float, cap: float) -> WidthResult:
    """Eq. 3 in closed form: the widest obstacle-free band along ``p_c -> p_g``.

    Args:
        p_c: robot position ``(2,)``, m.
        p_g: local goal ``(2,)``, m (also sets R_n = |p_g - p_c|).
        points: obstacle points ``(K, 2)``, m.
        region_width: R_m, m.
        cap: the most free distance counted on one side, m.
    """
    lat, n, _ = _local_offsets(p_c, p_g, points, region_width)
    left = min(cap, float(lat[lat >= 0].min())) if np.any(lat >= 0) else cap
    right = min(cap, float(-lat[lat <= 0].max())) if np.any(lat <= 0) else cap
    shifted = np.asarray(p_g, float) + n * 0.5 * (left - right)
    return WidthResult(left + right, left, right, shifted)


def width_check_casadi(p_c: np.ndarray, p_g: np.ndarray, points: np.ndarray, region_width: float, cap: float) -> float:
    """Eq. 3 as the optimisation problem, solved by CasADi/IPOPT (reference for the closed form)."""
    import casadi as ca

    lat, _, _ = _local_offsets(p_c, p_g, points, region_width)
    opti = ca.Opti()
    bl, br = opti.variable(), opti.variable()
    opti.minimize(-((bl + br) ** 2))
    opti.subject_to(opti.bounded(0, bl, cap))
    opti.subject_to(opti.bounded(0, br, cap))
    for q in lat[lat >= 0]:
        opti.subject_to(bl <= float(q))
    for q in lat[lat <= 0]:
        opti.subject_to(br <= float(-q))
    opti.set_initial(bl, 0.0)
    opti.set_initial(br, 0.0)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10})
    sol = opti.solve()
    return float(sol.value(bl) + sol.value(br))


@dataclass(frozen=True)
class WidthDetection:
    """Result of Algorithm 1.

    Attributes:
        refined_goal: p_ig,r (Eq. 4 applied to p_ig,w, or p_ig,w when refinement is off).
        width: w_c* — the width re-checked towards the refined goal, m.
        shifted_goal: p_ig,w after the loop.
        heading: theta* — direction of motion, from ``p_c`` to the refined goal, rad.
        iterations: loop iterations run.
    """

    refined_goal: np.ndarray
    width: float
    shifted_goal: np.ndarray
    heading: float
    iterations: int


def find_max_feasible_width(
    p_c: np.ndarray,
    p_g: np.ndarray,
    points: np.ndarray,
    region_width: float,
    cap: float,
    i_max: int,
    w_th: float,
    theta_th: float,
    refine: Callable[[np.ndarray], np.ndarray] | None = None,
) -> WidthDetection:
    """Algorithm 1 (Width Detection).

    The paper's angles ``arccos(p . p_c / |p| |p_c|)`` compare position vectors; we read them as
    the direction from the robot to the (shifted) goal, so ``theta_wd`` is how far the shifted
    goal has turned away from the original one.  The loop runs while fewer than ``i_max``
    iterations ran, ``|theta_wd| < theta_th`` and the width still changes by more than ``w_th``.
    """
    p_c = np.asarray(p_c, float)
    p_w = np.asarray(p_g, float)
    d0 = p_w - p_c
    theta0 = float(np.arctan2(d0[1], d0[0]))
    w_l, w_c, theta_wd, it = 0.0, 2.0 * w_th, 0.0, 0
    while it < i_max and abs(theta_wd) < theta_th and abs(w_c - w_l) > w_th:
        w_l = w_c
        res = width_check(p_c, p_w, points, region_width, cap)
        w_c, p_w = res.width, res.shifted_goal
        d = p_w - p_c
        theta_wd = float(wrap_angle(np.arctan2(d[1], d[0]) - theta0))
        it += 1
    p_r = refine(p_w) if refine is not None else p_w
    w_star = width_check(p_c, p_r, points, region_width, cap).width
    d = p_r - p_c
    heading = float(np.arctan2(d[1], d[0])) if np.hypot(*d) > 1e-6 else theta0
    return WidthDetection(np.asarray(p_r, float), w_star, p_w, heading, it)
