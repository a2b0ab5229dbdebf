"""Consensus reference state (Eq. 6), reference input (Eq. 7) and the formation error (FRMBias)."""

from __future__ import annotations

import numpy as np

from deform_env.geometry import wrap_angle
from deform_env.metrics import formation_distance_error

__all__ = ["consensus_reference", "reference_input", "formation_bias"]


def consensus_reference(i: int, positions: np.ndarray, offsets: np.ndarray, local_goal: np.ndarray, neighbours: np.ndarray | None = None) -> np.ndarray:
    """Eq. 6: robot i's reference position.

    ``x_ir = (sum_{j in N_i} (x_j + p_f,ij) + p_ig,r) / (|N_i| + 1)`` with ``p_f,ij = p_f,i - p_f,j``.

    Args:
        i: robot index.
        positions: ``(N, 2)`` current positions, m.
        offsets: ``(N, 2)`` each robot's assigned slot offset, rotated into the world frame, m.
        local_goal: robot i's (refined) local goal p_ig,r, m.
        neighbours: ``(N,)`` bool, the robots N_i may average (default: every other robot, the
            paper); i itself is never one.
    """
    p = np.asarray(positions, float)
    n = len(p)
    others = [j for j in range(n) if j != i and (neighbours is None or neighbours[j])]
    votes = p[others] + offsets[i] - offsets[others]
    return (votes.sum(axis=0) + np.asarray(local_goal, float)) / (len(others) + 1)


def reference_input(state: np.ndarray, target: np.ndarray, x_th: float, v_max: float, w_max: float, form: str = "paper") -> tuple[float, float]:
    """Eq. 7: the reference input (v_ir, w_ir) towards ``target``.

    Eq. 7a: ``v = v_max * min(1, |p_e| / x_th)``.  Eq. 7b (``form="paper"``):
    ``w = w_max / pi * arccos(v_r . p_e / |v_r| |p_e|)`` — the paper's arccos is the magnitude of
    the heading error; the turn takes its sign from the side the target is on.  ``form="code"``:
    the released code's ``w = sign(phi) * w_max / 2 * (1 - cos(phi))``.

    Args:
        state: ``(3,)`` x, y, heading.
        target: ``(2,)`` reference position.
    """
    e = np.asarray(target, float) - np.asarray(state[:2], float)
    dist = float(np.hypot(*e))
    if dist < 1e-9:
        return 0.0, 0.0
    v = v_max * min(1.0, dist / x_th)
    phi = float(wrap_angle(np.arctan2(e[1], e[0]) - state[2]))
    if form == "paper":
        w = np.sign(phi) * w_max / np.pi * abs(phi)
    elif form == "code":
        w = np.sign(phi) * 0.5 * w_max * (1.0 - np.cos(phi))
    else:
        raise ValueError(f"form must be 'paper' or 'code', got {form!r}")
    return float(v), float(w)


def formation_bias(positions: np.ndarray, offsets: np.ndarray) -> float:
    """The released code's FRMBias (m): ``sum_i |mean_{j != i}(p_j + p_f,i - p_f,j) - p_i|``.

    Zero when the team holds the formation exactly (at any position).  It is the per-sample
    e_dist of Eq. 9-10, so it is computed by :func:`deform_env.metrics.formation_distance_error`.
    """
    return formation_distance_error(positions, offsets)
