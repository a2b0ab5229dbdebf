"""Formation, outcome and safety metrics as pure functions (the paper's Eqs. 9-13; ``docs/metrics.md``).

Notation: ``P`` is ``(N, 2)`` robot positions; a *target* is ``(N, 2)`` desired positions or
offsets **in robot order** (row i is what robot i should hold, i.e. the assignment is already
applied) — only differences between rows matter for every error below.

=====================================  ============================================================
function                               definition
=====================================  ============================================================
:func:`formation_distance_error`       Eq. 9-10 per sample, the DEFORM code's FRMBias:
                                       ``sum_i |mean_{j != i}(p_j + p*_i - p*_j) - p_i|`` (m);
                                       = ``N / (N - 1) sum_i |e_i - mean(e)|`` with ``e = p - p*``,
                                       translation-invariant, a *sum* over robots (one robot off by
                                       d gives 2 d for any N)
:func:`translation_rms_error`          e_T: ``sqrt(mean_i |e_i - mean(e)|^2)`` (m), the per-robot
                                       RMS form that does not grow with N
:func:`normalized_laplacian`           Eq. 11-12 on the complete graph, edge weights
                                       ``|p_i - p_j|^2`` (``weights="sq"``, the reference code and
                                       our default) or ``|p_i - p_j|`` (``"dist"``, the paper's text)
:func:`similarity_error`               Eq. 13 per sample: ``|L^(P) - L^(P*)|_F^2``
:func:`procrustes_se2_error`           e_SE2: RMS residual after the best rotation + translation
:func:`procrustes_sim_error`           e_Sim: ``|P - (s R P* + c)|_F / |P - mean(P)|_F`` in [0, 1]
:func:`label_free`                     any of the above minimised over the assignment (brute force
                                       for N <= 5, else alternating Hungarian / Procrustes steps)
:func:`time_average`                   the episode value: the mean of the samples taken every
                                       ``dt`` = 0.5 s.  Eq. 10 divides by ``sum_d t_d``, which is
                                       not a mean (a constant error of 1 scores 0.03 over 60 s and
                                       0.008 over 240 s, so slow runs would look better); we use the
                                       time average, and ``reading="per_time"`` reproduces the
                                       "divided by the total time" reading (x 1 / dt)
:func:`convergence_time`               first time after which the error stays <= threshold for
                                       ``hold`` seconds (2 s; thresholds 0.4 m for E_dist, 0.02
                                       for E_sim); None if never (right-censored)
:func:`wilson_interval`                Wilson score interval of a success rate
=====================================  ============================================================
"""

from __future__ import annotations

import itertools
import math

import numba as nb
import numpy as np
from scipy.optimize import linear_sum_assignment

__all__ = [
    "formation_distance_error",
    "translation_rms_error",
    "normalized_laplacian",
    "similarity_error",
    "procrustes_se2_error",
    "procrustes_sim_error",
    "label_free",
    "time_average",
    "convergence_time",
    "wilson_interval",
    "EpisodeMetrics",
]


def _pair(positions: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p, t = np.asarray(positions, float).reshape(-1, 2), np.asarray(target, float).reshape(-1, 2)
    if p.shape != t.shape:
        raise ValueError(f"positions {p.shape} and target {t.shape} must have the same shape")
    return p, t


def formation_distance_error(positions: np.ndarray, target: np.ndarray) -> float:
    """Eq. 9-10 per sample (m): ``sum_i |mean_{j != i}(p_j + p*_i - p*_j) - p_i|``."""
    p, t = _pair(positions, target)
    n = len(p)
    if n < 2:
        return 0.0
    e = p - t
    return float(n / (n - 1) * np.linalg.norm(e - e.mean(axis=0), axis=1).sum())


def translation_rms_error(positions: np.ndarray, target: np.ndarray) -> float:
    """e_T (m): RMS of ``e_i - mean(e)`` with ``e = p - p*`` (translation-only Procrustes residual)."""
    p, t = _pair(positions, target)
    e = p - t
    return float(np.sqrt(((e - e.mean(axis=0)) ** 2).sum(axis=1).mean()))


def normalized_laplacian(points: np.ndarray, weights: str = "sq") -> np.ndarray:
    """Eq. 11-12: ``I - D^-1/2 A D^-1/2`` of the complete graph on ``points (N, 2)``."""
    p = np.asarray(points, float).reshape(-1, 2)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    if weights == "sq":
        a = d2
    elif weights == "dist":
        a = np.sqrt(d2)
    else:
        raise ValueError(f"weights must be 'sq' or 'dist', got {weights!r}")
    deg = a.sum(axis=1)
    inv = np.where(deg > 0, 1.0 / np.sqrt(np.maximum(deg, 1e-300)), 0.0)
    return np.eye(len(p)) - inv[:, None] * a * inv[None, :]


def similarity_error(positions: np.ndarray, target: np.ndarray, weights: str = "sq") -> float:
    """Eq. 13 per sample: ``|L^(P) - L^(P*)|_F^2`` (dimensionless; rows in robot order)."""
    p, t = _pair(positions, target)
    return float(((normalized_laplacian(p, weights) - normalized_laplacian(t, weights)) ** 2).sum())


def _kabsch(p: np.ndarray, t: np.ndarray, scale: bool) -> tuple[np.ndarray, float, np.ndarray]:
    """Best rotation R (and scale s) with p ~ s R t + c (no reflection)."""
    pc, tc = p - p.mean(axis=0), t - t.mean(axis=0)
    u, sig, vt = np.linalg.svd(pc.T @ tc)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    dm = np.diag([1.0, d])
    rot = u @ dm @ vt
    s = float((sig * np.diag(dm)).sum() / max((tc**2).sum(), 1e-300)) if scale else 1.0
    return rot, s, p.mean(axis=0) - s * t.mean(axis=0) @ rot.T


def procrustes_se2_error(positions: np.ndarray, target: np.ndarray) -> float:
    """e_SE2 (m): ``min_{R, c} sqrt(mean_i |p_i - (R p*_i + c)|^2)`` (Kabsch)."""
    p, t = _pair(positions, target)
    rot, _, c = _kabsch(p, t, scale=False)
    return float(np.sqrt(((p - (t @ rot.T + c)) ** 2).sum(axis=1).mean()))


def procrustes_sim_error(positions: np.ndarray, target: np.ndarray) -> float:
    """e_Sim (in [0, 1]): ``min_{s, R, c} |P - (s R P* + c)|_F / |P - mean(P)|_F`` (Umeyama)."""
    p, t = _pair(positions, target)
    spread = float(np.sqrt(((p - p.mean(axis=0)) ** 2).sum()))
    if spread < 1e-12:
        return 0.0
    rot, s, c = _kabsch(p, t, scale=True)
    return float(np.sqrt(((p - (s * t @ rot.T + c)) ** 2).sum()) / spread)


def label_free(error, positions: np.ndarray, target: np.ndarray, iterations: int = 10) -> float:
    """``error`` minimised over which robot holds which target row.

    Exact (all permutations) for N <= 5.  Beyond, alternating steps from 36 starting rotations
    (the target centred on the team and turned in 10 degree steps): assign by the Hungarian
    method on squared distances, align the target to that assignment by the best rotation and
    translation, repeat until the assignment is stable; the smallest error found is returned.
    """
    p, t = _pair(positions, target)
    n = len(p)
    if n <= 5:
        return min(error(p, t[list(perm)]) for perm in itertools.permutations(range(n)))
    best = error(p, t)
    tc = t - t.mean(axis=0)
    for ang in np.arange(36) * (2 * np.pi / 36):
        c, s = np.cos(ang), np.sin(ang)
        aligned = tc @ np.array([[c, s], [-s, c]]) + p.mean(axis=0)
        perm = None
        for _ in range(iterations):
            _, cols = linear_sum_assignment(((p[:, None] - aligned[None]) ** 2).sum(-1))
            if perm is not None and np.array_equal(cols, perm):
                break
            perm = cols
            rot, _, off = _kabsch(p, t[perm], scale=False)
            aligned = t @ rot.T + off
        best = min(best, error(p, t[perm]))
    return float(best)


def time_average(samples: list[float] | np.ndarray, dt: float = 0.5, reading: str = "mean") -> float:
    """Episode value of per-sample errors taken every ``dt`` seconds (see module docstring).

    ``reading="mean"`` (ours): ``(1 / D) sum_d E(t_d)``; ``"per_time"``: ``sum_d E(t_d) / (D dt)``;
    ``"literal"``: Eq. 10 as printed, ``sum_d E(t_d) / sum_d t_d`` with ``t_d = d dt``.
    """
    e = np.asarray(samples, float)
    if e.size == 0:
        return float("nan")
    if reading == "mean":
        return float(e.mean())
    if reading == "per_time":
        return float(e.sum() / (e.size * dt))
    if reading == "literal":
        return float(e.sum() / max(dt * np.arange(1, e.size + 1).sum(), 1e-300))
    raise ValueError(f"reading must be 'mean', 'per_time' or 'literal', got {reading!r}")


def convergence_time(times: np.ndarray, errors: np.ndarray, threshold: float, hold: float = 2.0, start: float = 0.0) -> float | None:
    """``inf {t >= start : E(tau) <= threshold for all tau in [t, t + hold]} - start`` (s), or None.

    A run whose error is below the threshold at the end but for less than ``hold`` counts as not
    converged (right-censored).
    """
    t, e = np.asarray(times, float), np.asarray(errors, float)
    ok = (e <= threshold) & (t >= start)
    k = 0
    while k < len(t):
        if ok[k]:
            j = k
            while j < len(t) and ok[j]:
                if t[j] - t[k] >= hold - 1e-9:
                    return float(t[k] - start)
                j += 1
            k = j
        k += 1
    return None


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of ``successes / trials`` (95 % by default)."""
    if trials <= 0:
        return (float("nan"), float("nan"))
    ph = successes / trials
    den = 1 + z * z / trials
    centre = (ph + z * z / (2 * trials)) / den
    half = z * math.sqrt(ph * (1 - ph) / trials + z * z / (4 * trials * trials)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


@nb.njit(cache=True)
def _sample_errors(p, t, squared):  # pragma: no cover - compiled
    """(E_dist, E_sim, e_T, e_SE2, e_Sim) of one sample, as the pure functions compute them."""
    n = p.shape[0]
    ex, ey = p[:, 0] - t[:, 0], p[:, 1] - t[:, 1]
    mx, my = ex.mean(), ey.mean()
    e_dist, e_t = 0.0, 0.0
    for i in range(n):
        d2 = (ex[i] - mx) ** 2 + (ey[i] - my) ** 2
        e_dist += np.sqrt(d2)
        e_t += d2
    e_dist = e_dist * n / (n - 1) if n > 1 else 0.0
    e_t = np.sqrt(e_t / n)
    # normalised Laplacians of both point sets; both matrices are symmetric bit for bit (a
    # difference negated is exact, and so is a product's order), so each entry above the
    # diagonal is computed once and mirrored
    lp = np.empty((n, n))
    lt = np.empty((n, n))
    a = np.empty((n, n))
    deg = np.empty(n)
    for which in range(2):
        q = p if which == 0 else t
        for i in range(n):
            for j in range(i, n):
                d = (q[i, 0] - q[j, 0]) ** 2 + (q[i, 1] - q[j, 1]) ** 2
                a[i, j] = a[j, i] = d if squared else np.sqrt(d)
        for i in range(n):  # a.sum(axis=1), as numba sums it: in order, from zero
            acc = 0.0
            for j in range(n):
                acc += a[i, j]
            deg[i] = acc
        out = lp if which == 0 else lt
        for i in range(n):
            for j in range(i, n):
                inv = 1.0 / np.sqrt(deg[i] * deg[j]) if deg[i] > 0 and deg[j] > 0 else 0.0
                out[i, j] = out[j, i] = (1.0 if i == j else 0.0) - a[i, j] * inv
    e_sim = 0.0  # ((lp - lt) ** 2).sum(): numba sums in order, from zero
    for i in range(n):
        for j in range(n):
            e_sim += (lp[i, j] - lt[i, j]) ** 2
    # closed-form 2-D Procrustes (rotation, and rotation + scale), no reflection
    pcx, pcy = p[:, 0] - p[:, 0].mean(), p[:, 1] - p[:, 1].mean()
    tcx, tcy = t[:, 0] - t[:, 0].mean(), t[:, 1] - t[:, 1].mean()
    sa = (tcx * pcx + tcy * pcy).sum()
    sb = (tcx * pcy - tcy * pcx).sum()
    pp = (pcx**2 + pcy**2).sum()
    tt = (tcx**2 + tcy**2).sum()
    r = np.sqrt(sa * sa + sb * sb)
    e_se2 = np.sqrt(max(0.0, pp + tt - 2.0 * r) / n)
    e_s = 0.0
    if pp > 1e-24:
        e_s = np.sqrt(max(0.0, pp - (r * r / tt if tt > 1e-24 else 0.0))) / np.sqrt(pp)
    return e_dist, e_sim, e_t, e_se2, e_s


class EpisodeMetrics:
    """Accumulates the paper's formation errors over an episode, sampled every ``sample_dt``.

    Feed it every control step with :meth:`record`; it keeps one sample per ``sample_dt``
    (0.5 s, as the paper).  Each target is ``(N, 2)`` desired positions or offsets in robot
    order, or None when not available (a policy that commands no formation has no own target).

    Args:
        sample_dt: sampling period, s.
        weights: edge weights of e_sim (``"sq"`` or ``"dist"``).
    """

    TARGETS = ("own", "nominal", "oracle")

    def __init__(self, sample_dt: float = 0.5, weights: str = "sq") -> None:
        self.sample_dt, self.weights = sample_dt, weights
        self.times: list[float] = []
        self.samples: dict[str, dict[str, list[float]]] = {k: {} for k in self.TARGETS}
        self._next = 0.0

    def due(self, t: float) -> bool:
        """Whether a sample is taken at time ``t`` (s): one ``sample_dt`` after the last."""
        return t + 1e-9 >= self._next

    def record(self, t: float, positions: np.ndarray, own: np.ndarray | None, nominal: np.ndarray | None, oracle: np.ndarray | None = None) -> None:
        """One sample at time ``t`` (s), if one is :meth:`due`."""
        if not self.due(t):
            return
        self._next = t + self.sample_dt
        self.times.append(t)
        for name, target in (("own", own), ("nominal", nominal), ("oracle", oracle)):
            if target is None:
                continue
            s = self.samples[name]
            p, q = _pair(positions, target)
            for key, val in zip(("e_dist", "e_sim", "e_T", "e_SE2", "e_Sim"), _sample_errors(p, q, self.weights == "sq")):
                s.setdefault(key, []).append(float(val))

    def summary(self) -> dict[str, float]:
        """Time averages ``{"<metric>_<target>": value}`` (metres, e_sim and e_Sim dimensionless)."""
        out: dict[str, float] = {}
        for name, s in self.samples.items():
            for metric, values in s.items():
                out[f"{metric}_{name}"] = time_average(values, self.sample_dt)
        return out
