"""Task assignment (Eq. 5) by optimal transport, and leader remapping.

``ot.emd`` (POT, the paper's library) on the robot-to-slot cost matrix with unit masses returns
a permutation matrix: robot i takes slot ``perm[i]``.  The paper's cost is the distance
(``"euclidean"``); the authors' code uses POT's default squared distance (``"sqeuclidean"``).
Ties between equally good permutations (symmetric shapes) are broken deterministically by a
tiny index-dependent perturbation of the costs.  The robot given slot 0 — the front-centre
slot — becomes the leader.

POT is imported without its PyTorch backend when neither POT nor torch is loaded yet: the
assignment passes NumPy arrays only, and POT's backend module would otherwise import torch
(about 2 s per process, in every evaluation worker).  Import ``ot`` or ``torch`` before this
package to keep POT's torch backend in the same process.
"""

from __future__ import annotations

import os
import sys

import numpy as np


def _import_pot():
    """``import ot``, with ``POT_BACKEND_DISABLE_PYTORCH`` set for the import only when neither
    ``ot`` nor ``torch`` is loaded and the variable is not set already (the environment is
    left as it was)."""
    key = "POT_BACKEND_DISABLE_PYTORCH"
    if "ot" in sys.modules or "torch" in sys.modules or key in os.environ:
        import ot

        return ot
    os.environ[key] = "1"
    try:
        import ot
    finally:
        del os.environ[key]
    return ot


ot = _import_pot()

__all__ = ["assign_slots", "leader_of"]


def assign_slots(positions: np.ndarray, targets: np.ndarray, metric: str = "euclidean") -> np.ndarray:
    """Eq. 5: the assignment of robots to slots that minimises the total cost.

    Args:
        positions: ``(N, 2)`` robot positions, m.
        targets: ``(N, 2)`` slot positions in the world, m.
        metric: ``"euclidean"`` or ``"sqeuclidean"``.

    Returns:
        ``perm (N,)``: robot i is assigned slot ``perm[i]``.
    """
    if metric not in ("euclidean", "sqeuclidean"):
        raise ValueError(f"metric must be 'euclidean' or 'sqeuclidean', got {metric!r}")
    p, t = np.asarray(positions, float), np.asarray(targets, float)
    n = len(p)
    cost = ot.dist(p, t, metric=metric)
    scale = max(float(cost.max()), 1e-9)
    cost = cost + 1e-9 * scale * np.add.outer(np.arange(n), np.arange(n) * n) / (n * n)
    plan = ot.emd(np.ones(n), np.ones(n), cost)
    return np.argmax(plan, axis=1).astype(int)


def leader_of(perm: np.ndarray) -> int:
    """Index of the robot holding slot 0 (the leader)."""
    return int(np.flatnonzero(np.asarray(perm) == 0)[0])
