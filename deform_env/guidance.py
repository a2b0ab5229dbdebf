"""The paper's "known global path": A* on an inflated occupancy grid, and look-ahead points.

At reset the env rasterises the true obstacle map on a 0.1 m grid, blocks every cell whose
centre is closer than ``robot radius + margin`` to an obstacle, and runs an 8-connected A*
(octile heuristic) from the team's start centroid to the goal.  Each cell's step cost is
raised near obstacles (``clearance_weight``, up to ``preferred_clearance`` metres) so the
path keeps to the middle of corridors, as a formation needs.  The cell path is smoothed with
a moving average (kept only where it stays free) and resampled every 0.1 m.

Each robot's *look-ahead point* is the point ``lookahead`` metres (1.3 m, the authors' value)
further along the path from the robot's closest point on it.  The closest point is searched in
a window of arc length around the previous one, so a robot's progress never jumps to a distant
stretch of a winding path.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from .geometry import ObstacleSet

__all__ = ["GuidanceConfig", "OccupancyGrid", "GuidancePath", "plan_path", "grid_path", "PathNotFound"]


class PathNotFound(ValueError):
    """No collision-free grid path joins the two points."""


@dataclass(frozen=True)
class GuidanceConfig:
    """Parameters of the global path.

    Attributes:
        resolution: grid cell size, m.
        margin: extra inflation beyond the robot radius, m.
        lookahead: distance along the path from the closest point to the look-ahead point, m
            (the authors' ``forward_distance``).
        preferred_clearance: below this obstacle distance the step cost grows, m.
        clearance_weight: how much it grows (0 = plain shortest path).
        smoothing: moving-average window over path cells.
        window_back: how far back along the path the closest-point search looks, m.
        window_ahead: how far ahead it looks, m.
    """

    resolution: float = 0.1
    margin: float = 0.1
    lookahead: float = 1.3
    preferred_clearance: float = 1.0
    clearance_weight: float = 2.0
    smoothing: int = 7
    window_back: float = 1.0
    window_ahead: float = 3.0


@dataclass(frozen=True)
class OccupancyGrid:
    """Cells ``[ix, iy]`` with centres ``origin + (i + 0.5) * resolution``.

    Attributes:
        origin: lower-left corner, m.
        resolution: cell size, m.
        clearance: ``(nx, ny)`` signed distance from each cell centre to the nearest obstacle, m.
        blocked: ``(nx, ny)`` True where ``clearance < inflation``.
        inflation: the blocking radius, m.
    """

    origin: np.ndarray
    resolution: float
    clearance: np.ndarray
    blocked: np.ndarray
    inflation: float

    @staticmethod
    def build(obstacles: ObstacleSet, inflation: float, resolution: float = 0.1) -> OccupancyGrid:
        (x0, y0), (x1, y1) = obstacles.bounds
        nx = max(1, int(np.ceil((x1 - x0) / resolution)))
        ny = max(1, int(np.ceil((y1 - y0) / resolution)))
        xs = x0 + (np.arange(nx) + 0.5) * resolution
        ys = y0 + (np.arange(ny) + 0.5) * resolution
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        clear = obstacles.signed_distance(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(nx, ny)
        return OccupancyGrid(np.array([x0, y0]), resolution, clear, clear < inflation, inflation)

    @staticmethod
    def from_points(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, inflation: float, resolution: float = 0.1) -> OccupancyGrid:
        """A grid over the box ``[lo, hi]`` (m) from obstacle sample points ``(K, 2)`` — what a
        robot has seen, not the map: each cell's clearance is the distance from its centre to
        the nearest point (inf with no points)."""
        from scipy.spatial import cKDTree

        lo = np.asarray(lo, float)
        nx = max(1, int(np.ceil((float(hi[0]) - lo[0]) / resolution)))
        ny = max(1, int(np.ceil((float(hi[1]) - lo[1]) / resolution)))
        xs = lo[0] + (np.arange(nx) + 0.5) * resolution
        ys = lo[1] + (np.arange(ny) + 0.5) * resolution
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.asarray(points, float).reshape(-1, 2)
        if len(pts):
            clear = cKDTree(pts).query(np.stack([gx.ravel(), gy.ravel()], 1))[0].reshape(nx, ny)
        else:
            clear = np.full((nx, ny), np.inf)
        return OccupancyGrid(lo.copy(), resolution, clear, clear < inflation, inflation)

    def cell_of(self, p: np.ndarray) -> tuple[int, int]:
        i = np.floor((np.asarray(p, float) - self.origin) / self.resolution).astype(int)
        i = np.clip(i, 0, np.array(self.blocked.shape) - 1)
        return int(i[0]), int(i[1])

    def center_of(self, cells: np.ndarray) -> np.ndarray:
        return self.origin + (np.asarray(cells, float) + 0.5) * self.resolution

    def is_free(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, float).reshape(-1, 2)
        idx = np.floor((pts - self.origin) / self.resolution).astype(int)
        inside = np.all((idx >= 0) & (idx < np.array(self.blocked.shape)), axis=1)
        idx = np.clip(idx, 0, np.array(self.blocked.shape) - 1)
        return inside & ~self.blocked[idx[:, 0], idx[:, 1]]

    def nearest_free(self, p: np.ndarray, max_dist: float) -> tuple[int, int] | None:
        """The free cell nearest to ``p`` within ``max_dist`` metres, or None."""
        ci, cj = self.cell_of(p)
        if not self.blocked[ci, cj]:
            return ci, cj
        r = int(np.ceil(max_dist / self.resolution))
        i0, i1 = max(ci - r, 0), min(ci + r + 1, self.blocked.shape[0])
        j0, j1 = max(cj - r, 0), min(cj + r + 1, self.blocked.shape[1])
        sub = ~self.blocked[i0:i1, j0:j1]
        if not sub.any():
            return None
        ii, jj = np.nonzero(sub)
        d2 = (ii + i0 - ci) ** 2 + (jj + j0 - cj) ** 2
        k = int(np.argmin(d2))
        if np.sqrt(d2[k]) * self.resolution > max_dist:
            return None
        return int(ii[k] + i0), int(jj[k] + j0)


@nb.njit(cache=True)
def _astar(blocked, cost, start, goal):  # pragma: no cover - compiled
    nx, ny = blocked.shape
    n = nx * ny
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    s = start[0] * ny + start[1]
    t = goal[0] * ny + goal[1]
    g[s] = 0.0
    gx, gy = goal[0], goal[1]
    heap = [(0.0, s)]
    di = np.array([1, -1, 0, 0, 1, 1, -1, -1])
    dj = np.array([0, 0, 1, -1, 1, -1, 1, -1])
    dc = np.array([1.0, 1.0, 1.0, 1.0, np.sqrt(2.0), np.sqrt(2.0), np.sqrt(2.0), np.sqrt(2.0)])
    while len(heap) > 0:
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == t:
            break
        ui, uj = u // ny, u % ny
        for k in range(8):
            vi, vj = ui + di[k], uj + dj[k]
            if vi < 0 or vj < 0 or vi >= nx or vj >= ny or blocked[vi, vj]:
                continue
            if k >= 4 and (blocked[ui, vj] or blocked[vi, uj]):
                continue  # no corner cutting
            v = vi * ny + vj
            ng = g[u] + dc[k] * 0.5 * (cost[ui, uj] + cost[vi, vj])
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                ax, ay = abs(vi - gx), abs(vj - gy)
                h = max(ax, ay) + (np.sqrt(2.0) - 1.0) * min(ax, ay)
                heapq.heappush(heap, (ng + h, v))
    if not closed[t]:
        return np.zeros((0, 2), np.int64)
    out = []
    u = t
    while u != -1:
        out.append(u)
        u = parent[u]
    res = np.empty((len(out), 2), np.int64)
    for k in range(len(out)):
        u = out[len(out) - 1 - k]
        res[k, 0] = u // ny
        res[k, 1] = u % ny
    return res


@nb.njit(cache=True)
def _point_at(q, pts, s):  # pragma: no cover - compiled
    out = np.empty((q.shape[0], 2))
    _point_at_into(q, 0.0, pts, s, out)
    return out


@nb.njit(cache=True, _nrt=False)
def _point_at_into(q, shift, pts, s, out):  # pragma: no cover - compiled
    """The points ``(R, 2)`` at arc lengths ``q + shift`` (clamped to the path) into ``out``
    (``shift`` 0: ``q`` itself, not ``q + 0.0``)."""
    for r in range(q.shape[0]):
        x = min(max(q[r] + shift if shift != 0.0 else q[r], 0.0), s[-1])
        k = min(max(np.searchsorted(s, x, side="right") - 1, 0), s.shape[0] - 2)
        seg = s[k + 1] - s[k]
        t = 0.0 if seg <= 0.0 else (x - s[k]) / seg
        out[r, 0] = pts[k, 0] + t * (pts[k + 1, 0] - pts[k, 0])
        out[r, 1] = pts[k, 1] + t * (pts[k + 1, 1] - pts[k, 1])


@nb.njit(cache=True, inline="always")
def _closest_on(x, y, tab, s, k):  # pragma: no cover - compiled
    """Squared distance from ``(x, y)`` to segment k of the path table ``tab``
    (:attr:`GuidancePath.table`), and the arc length of its closest point.

    The segment's parameter ``t`` is ``clip(dot / ll, 0, 1)``; where ``dot <= 0`` or
    ``dot >= ll`` the quotient would be clipped to 0 or 1 (a correctly rounded quotient is
    monotone), so the division is skipped there and the point and arc length are those of
    ``t`` = 0 or 1, computed by the same operations."""
    ax, ay = tab[k, 0], tab[k, 1]
    ex, ey, ll = tab[k, 2], tab[k, 3], tab[k, 4]
    dot = (x - ax) * ex + (y - ay) * ey
    if dot <= 0.0:
        dx, dy = x - ax, y - ay
        return dx * dx + dy * dy, s[k]
    if dot >= ll:
        dx, dy = x - (ax + ex), y - (ay + ey)
        return dx * dx + dy * dy, s[k] + tab[k, 5]
    t = min(1.0, dot / ll)
    dx, dy = x - (ax + t * ex), y - (ay + t * ey)
    return dx * dx + dy * dy, s[k] + t * tab[k, 5]


@nb.njit(cache=True)
def _path_table(pts):  # pragma: no cover - compiled
    """``(K, 6)``: each vertex of ``pts (K, 2)``, then its segment's direction ``(ex, ey)``,
    squared length ``ll`` (at least 1e-18) and length ``sqrt(ll)``, m (zeros on the last row)."""
    k = pts.shape[0]
    out = np.zeros((k, 6))
    for i in range(k):
        out[i, 0], out[i, 1] = pts[i, 0], pts[i, 1]
        if i + 1 < k:
            ex, ey = pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1]
            ll = max(ex * ex + ey * ey, 1e-18)
            out[i, 2], out[i, 3], out[i, 4], out[i, 5] = ex, ey, ll, np.sqrt(ll)
    return out


@nb.njit(cache=True)
def _project(p, tab, s, hint, back, ahead):  # pragma: no cover - compiled
    """Arc length of each point's closest path point within ``[hint - back, hint + ahead]``
    (the first closest segment in path order), else of its closest point on the whole path;
    ``tab``: the path's :attr:`GuidancePath.table` ``(K, 6)``.

    A segment's closest point lies between its end arc lengths, so only the segments whose arc
    lengths meet the window (with 1 um of margin) are measured; the result is the one a scan
    of every segment gives."""
    out = np.empty(p.shape[0])
    _project_into(p, tab, s, hint, back, ahead, out)
    return out


@nb.njit(cache=True, _nrt=False)
def _project_into(p, tab, s, hint, back, ahead, out):  # pragma: no cover - compiled
    """:func:`_project` into ``out`` ``(R,)``."""
    if tab.shape[1] != 6:
        raise ValueError("_project takes the path's table (GuidancePath.table, (K, 6)), not its points")
    m = tab.shape[0] - 1
    for r in range(p.shape[0]):
        x, y = p[r, 0], p[r, 1]
        lo_s, hi_s = hint[r] - back, hint[r] + ahead
        k0 = min(max(np.searchsorted(s, lo_s - 1e-6, side="left") - 1, 0), m)
        k1 = min(np.searchsorted(s, hi_s + 1e-6, side="right"), m)
        best, best_s = np.inf, 0.0
        for k in range(k0, k1):
            d2, sk = _closest_on(x, y, tab, s, k)
            if d2 < best and sk >= lo_s and sk <= hi_s:
                best, best_s = d2, sk
        if best < np.inf:
            out[r] = best_s
            continue
        any_best, any_s = np.inf, 0.0
        for k in range(m):
            d2, sk = _closest_on(x, y, tab, s, k)
            if d2 < any_best:
                any_best, any_s = d2, sk
        out[r] = any_s


@dataclass(frozen=True)
class GuidancePath:
    """A polyline with arc-length parametrisation.

    Attributes:
        points: ``(K, 2)`` vertices from start to goal, m.
        s: ``(K,)`` cumulative arc length at each vertex, m.
        table: ``(K, 6)`` (derived) each vertex and its segment's direction, squared length and
            length, m: the form the compiled projection takes (``_path_table``).
    """

    points: np.ndarray
    s: np.ndarray
    table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "table", _path_table(np.ascontiguousarray(self.points, dtype=np.float64).reshape(-1, 2)))

    @staticmethod
    def from_points(points: np.ndarray) -> GuidancePath:
        pts = np.asarray(points, float).reshape(-1, 2)
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        return GuidancePath(pts, np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def point_at(self, s: np.ndarray) -> np.ndarray:
        """Points ``(..., 2)`` at arc lengths ``s`` (clamped to the path)."""
        s = np.asarray(s, dtype=np.float64)
        return _point_at(np.ascontiguousarray(s.reshape(-1)), self.points, self.s).reshape(*s.shape, 2)

    def project(self, positions: np.ndarray, s_hint: np.ndarray | None, back: float, ahead: float) -> np.ndarray:
        """Arc length of the closest path point to each position.

        Args:
            positions: ``(R, 2)``.
            s_hint: ``(R,)`` previous arc lengths; the search is limited to
                ``[s_hint - back, s_hint + ahead]``.  None searches the whole path.
        """
        p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
        if s_hint is None:
            h = np.zeros(len(p))
            back = ahead = np.inf
        else:
            h = np.ascontiguousarray(s_hint, dtype=np.float64).reshape(-1)
        return _project(p, self.table, self.s, h, float(back), float(ahead))


def grid_path(grid: OccupancyGrid, start: tuple[int, int], goal: tuple[int, int], cost: np.ndarray | None = None) -> np.ndarray:
    """The cells ``(K, 2)`` of the cheapest 8-connected path from cell ``start`` to ``goal``
    through free cells (no corner cutting; step cost ``cost``, default 1 per cell), start
    first; empty if there is none."""
    c = np.ones(grid.blocked.shape) if cost is None else np.asarray(cost, float)
    return _astar(grid.blocked, c, np.array(start, np.int64), np.array(goal, np.int64))


def plan_path(
    grid: OccupancyGrid, start: np.ndarray, goal: np.ndarray, config: GuidanceConfig = GuidanceConfig()
) -> GuidancePath:
    """Shortest clearance-weighted grid path from ``start`` to ``goal``, smoothed.

    Raises:
        PathNotFound: if either end has no free cell within 0.5 m or no path joins them.
    """
    s = grid.nearest_free(start, 0.5)
    g = grid.nearest_free(goal, 0.5)
    if s is None:
        raise PathNotFound(f"start {np.round(start, 3).tolist()} is inside the inflated obstacles")
    if g is None:
        raise PathNotFound(f"goal {np.round(goal, 3).tolist()} is inside the inflated obstacles")
    pc = config.preferred_clearance
    cost = 1.0 + config.clearance_weight * np.clip((pc - grid.clearance) / pc, 0.0, 1.0)
    cells = _astar(grid.blocked, cost, np.array(s, np.int64), np.array(g, np.int64))
    if len(cells) == 0:
        raise PathNotFound(
            f"no collision-free path from {np.round(start, 3).tolist()} to {np.round(goal, 3).tolist()} "
            f"for a robot of radius {grid.inflation - config.margin:.3f} m"
        )
    pts = grid.center_of(cells)
    pts[0], pts[-1] = np.asarray(start, float), np.asarray(goal, float)
    w = config.smoothing
    if w > 1 and len(pts) > w:
        kernel = np.ones(w) / w
        pad = np.pad(pts, ((w // 2, w // 2), (0, 0)), mode="edge")
        sm = np.stack([np.convolve(pad[:, 0], kernel, "valid"), np.convolve(pad[:, 1], kernel, "valid")], 1)
        ok = grid.is_free(sm)
        pts = np.where(ok[:, None], sm, pts)
    pts = np.vstack([np.asarray(start, float), pts[1:-1], np.asarray(goal, float)]) if len(pts) > 2 else np.vstack(
        [np.asarray(start, float), np.asarray(goal, float)]
    )
    raw = GuidancePath.from_points(pts)
    n = max(2, int(np.ceil(raw.length / config.resolution)) + 1)
    return GuidancePath.from_points(raw.point_at(np.linspace(0.0, raw.length, n)))
