"""Local goals from a potential field: the refined goal (Eq. 4) and the avoidance goal (Eq. 2).

Both minimise ``w1 max(d_th - d_o(p), 0)^2 + w2 |p - anchor|^2`` with L-BFGS-B (scipy, analytic
gradient), where ``d_o(p)`` is the distance from ``p`` to the nearest known obstacle point.
Eq. 4 anchors at the shifted local goal ``p_ig,w`` (weights w_r1 = 5, w_r2 = 3, d_th,r = 1.2 m);
Eq. 2 anchors at the robot's position ``p_ic`` (w_o1 = 2, w_o2 = 8, d_th,o = 0.2 m).  With no
obstacle point within ``d_th`` the minimiser is the anchor itself and is returned unchanged.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

__all__ = ["refine_local_goal", "avoidance_goal"]


def _potential_goal(anchor: np.ndarray, points: np.ndarray, w1: float, w2: float, d_th: float) -> np.ndarray:
    anchor = np.asarray(anchor, float)
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return anchor.copy()
    pts = pts[((pts - anchor) ** 2).sum(1) <= (d_th + 2.0) ** 2]  # only points that can matter
    if len(pts) == 0 or np.min(np.linalg.norm(pts - anchor, axis=1)) >= d_th:
        return anchor.copy()

    def f(p: np.ndarray) -> tuple[float, np.ndarray]:
        diff = p - pts
        dist = np.sqrt((diff**2).sum(1))
        k = int(np.argmin(dist))
        d = max(float(dist[k]), 1e-9)
        h = max(d_th - d, 0.0)
        grad_d = diff[k] / d
        e = p - anchor
        return w1 * h * h + w2 * float(e @ e), -2.0 * w1 * h * grad_d + 2.0 * w2 * e

    res = minimize(f, anchor.copy(), jac=True, method="L-BFGS-B", options={"maxiter": 50, "gtol": 1e-6})
    return np.asarray(res.x, float)


def refine_local_goal(p_w: np.ndarray, points: np.ndarray, w_r1: float = 5.0, w_r2: float = 3.0, d_th_r: float = 1.2) -> np.ndarray:
    """Eq. 4: a local goal near ``p_w`` (p_ig,w) and farther from the nearest obstacle point."""
    return _potential_goal(p_w, points, w_r1, w_r2, d_th_r)


def avoidance_goal(p_c: np.ndarray, points: np.ndarray, w_o1: float = 2.0, w_o2: float = 8.0, d_th_o: float = 0.2) -> np.ndarray:
    """Eq. 2: a goal near the robot's position ``p_c`` that moves it away from the nearest obstacle."""
    return _potential_goal(p_c, points, w_o1, w_o2, d_th_o)
