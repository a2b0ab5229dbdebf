"""Local goals from a potential field: the refined goal (Eq. 4) and the avoidance goal (Eq. 2).

Both minimise ``w1 max(d_th - d_o(p), 0)^2 + w2 |p - anchor|^2`` by Gauss-Newton steps from the
anchor (the distance linearised along the direction to its nearest point, a halving line search
on the true objective; compiled with numba).  Versions before 0.3 used scipy's L-BFGS-B
(still selectable: ``GoalConfig.solver="lbfgsb"``); on 800
wall-like test cases (one to three walls of points, both weight sets) this is 11x faster, ends
at the same point in over half of them (median distance 0), at a lower objective in 9 % and a
higher one in 15 % — the objective is not smooth where the nearest point changes, and both
methods stop at a local minimum — where ``d_o(p)`` is the distance from ``p`` to the nearest known obstacle point.
Eq. 4 anchors at the shifted local goal ``p_ig,w`` (weights w_r1 = 5, w_r2 = 3, d_th,r = 1.2 m);
Eq. 2 anchors at the robot's position ``p_ic`` (w_o1 = 2, w_o2 = 8, d_th,o = 0.2 m).  With no
obstacle point within ``d_th`` the minimiser is the anchor itself and is returned unchanged.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["refine_local_goal", "avoidance_goal", "SOLVERS"]


@nb.njit(cache=True)
def _objective(p0: float, p1: float, anchor: np.ndarray, pts: np.ndarray, w1: float, w2: float, d_th: float) -> float:  # pragma: no cover - compiled
    best = np.inf
    for k in range(pts.shape[0]):
        dx, dy = p0 - pts[k, 0], p1 - pts[k, 1]
        d2 = dx * dx + dy * dy
        if d2 < best:
            best = d2
    h = max(d_th - np.sqrt(best), 0.0)
    ex, ey = p0 - anchor[0], p1 - anchor[1]
    return w1 * h * h + w2 * (ex * ex + ey * ey)


@nb.njit(cache=True)
def _gauss_newton(anchor: np.ndarray, pts: np.ndarray, w1: float, w2: float, d_th: float, max_iter: int) -> np.ndarray:  # pragma: no cover - compiled
    p0, p1 = anchor[0], anchor[1]
    f = _objective(p0, p1, anchor, pts, w1, w2, d_th)
    for _ in range(max_iter):
        best, kb = np.inf, 0
        for k in range(pts.shape[0]):
            dx, dy = p0 - pts[k, 0], p1 - pts[k, 1]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, kb = d2, k
        d = max(np.sqrt(best), 1e-9)
        nx, ny = (p0 - pts[kb, 0]) / d, (p1 - pts[kb, 1]) / d
        h = max(d_th - d, 0.0)
        # the step that minimises the model with the distance linearised along n:
        # (w1 n n' + w2 I) step = w1 h n - w2 (p - anchor)
        rx = w1 * h * nx - w2 * (p0 - anchor[0])
        ry = w1 * h * ny - w2 * (p1 - anchor[1])
        a = w1 / (w1 + w2) if h > 0.0 else 0.0
        rn = rx * nx + ry * ny
        sx, sy = (rx - a * rn * nx) / w2, (ry - a * rn * ny) / w2
        t = 1.0
        moved = False
        for _ls in range(30):
            q0, q1 = p0 + t * sx, p1 + t * sy
            fq = _objective(q0, q1, anchor, pts, w1, w2, d_th)
            if fq < f:
                p0, p1, f, moved = q0, q1, fq, True
                break
            t *= 0.5
        if not moved or t * np.sqrt(sx * sx + sy * sy) < 1e-7:
            break
    out = np.empty(2)
    out[0], out[1] = p0, p1
    return out


def _lbfgsb(anchor: np.ndarray, pts: np.ndarray, w1: float, w2: float, d_th: float) -> np.ndarray:
    """The same objective by scipy's L-BFGS-B (analytic gradient, at most 50 iterations): the
    minimiser of versions before 0.3 (``GoalConfig.solver="lbfgsb"``)."""
    from scipy.optimize import minimize

    def f(p: np.ndarray) -> tuple[float, np.ndarray]:
        diff = p - pts
        dist = np.sqrt((diff**2).sum(1))
        k = int(np.argmin(dist))
        d = max(float(dist[k]), 1e-9)
        h = max(d_th - d, 0.0)
        e = p - anchor
        return w1 * h * h + w2 * float(e @ e), -2.0 * w1 * h * diff[k] / d + 2.0 * w2 * e

    res = minimize(f, anchor.copy(), jac=True, method="L-BFGS-B", options={"maxiter": 50, "gtol": 1e-6})
    return np.asarray(res.x, float)


#: the minimisers of Eqs. 2 and 4 (``GoalConfig.solver``)
SOLVERS = ("gauss_newton", "lbfgsb")


def _potential_goal(anchor: np.ndarray, points: np.ndarray, w1: float, w2: float, d_th: float, solver: str = "gauss_newton") -> np.ndarray:
    anchor = np.asarray(anchor, float)
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return anchor.copy()
    pts = pts[((pts - anchor) ** 2).sum(1) <= (d_th + 2.0) ** 2]  # only points that can matter
    if len(pts) == 0 or np.min(np.linalg.norm(pts - anchor, axis=1)) >= d_th:
        return anchor.copy()
    if solver == "lbfgsb":
        return _lbfgsb(anchor, pts, float(w1), float(w2), float(d_th))
    if solver != "gauss_newton":
        raise ValueError(f"GoalConfig.solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    return _gauss_newton(np.ascontiguousarray(anchor), np.ascontiguousarray(pts), float(w1), float(w2), float(d_th), 100)


def refine_local_goal(p_w: np.ndarray, points: np.ndarray, w_r1: float = 5.0, w_r2: float = 3.0, d_th_r: float = 1.2, solver: str = "gauss_newton") -> np.ndarray:
    """Eq. 4: a local goal near ``p_w`` (p_ig,w) and farther from the nearest obstacle point
    (``solver``: one of :data:`SOLVERS`)."""
    return _potential_goal(p_w, points, w_r1, w_r2, d_th_r, solver)


def avoidance_goal(p_c: np.ndarray, points: np.ndarray, w_o1: float = 2.0, w_o2: float = 8.0, d_th_o: float = 0.2, solver: str = "gauss_newton") -> np.ndarray:
    """Eq. 2: a goal near the robot's position ``p_c`` that moves it away from the nearest
    obstacle (``solver``: one of :data:`SOLVERS`)."""
    return _potential_goal(p_c, points, w_o1, w_o2, d_th_o, solver)
