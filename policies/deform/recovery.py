"""Ways that exist, and getting a stalled team moving again (ours; the paper has neither).

The paper sends each robot to its local goal in a straight line (Eqs. 6-8) and has no rule for a
team that stops making progress.  In worlds it was not tuned on that leaves robots behind:

* a slot behind a wall: the robot drives at the wall, and the consensus of Eq. 6 holds the whole
  team back for it;
* a column whose slots ask two robots to pass each other where there is no room, or a hairpin
  around the free end of a wall: the team stops, or circles, until the time limit.

This module has the three parts that mend it, all reading only what the team has seen (its
shared obstacle memory, its lidar) and the broadcast:

=======================  ======================================================================
part                     what it does
=======================  ======================================================================
:class:`LocalPlanner`    a robot's way to its goal: the goal itself when the straight line is
                         clear of every seen obstacle point, else the first corner of a short
                         A* path on a grid built from the seen points (a goal inside the
                         inflated obstacles is moved to the nearest free cell)
:class:`StallMonitor`    the team's progress along the guidance path, measured by its mean
                         look-ahead point; "stalled" when it moved less than ``stall_progress``
                         in ``stall_s``
:class:`ColumnFollow`    the recovery mode: the team in a column, the robot farthest along the
                         path leading along the guidance path, every other robot following the
                         trail its predecessor actually drove — a way that exists
=======================  ======================================================================
"""

from __future__ import annotations

from collections import deque

import numpy as np

from deform_env.guidance import OccupancyGrid, grid_path

from .config import RecoveryConfig

__all__ = ["segment_clearance", "LocalPlanner", "StallMonitor", "ColumnFollow"]


def segment_clearance(p: np.ndarray, q: np.ndarray, points: np.ndarray) -> float:
    """The smallest distance (m) from the segment ``p``-``q`` to the points ``(K, 2)`` (inf if none)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    if len(pts) == 0:
        return float("inf")
    d = np.asarray(q, float) - np.asarray(p, float)
    L2 = float(d @ d)
    rel = pts - p
    t = np.clip(rel @ d / L2, 0.0, 1.0) if L2 > 1e-12 else np.zeros(len(pts))
    return float(np.sqrt(np.min(((rel - t[:, None] * d) ** 2).sum(1))))


class LocalPlanner:
    """A robot's way to a goal through what the team has seen.

    Args:
        config: ``RecoveryConfig`` (``clearance``: the straight line is clear when no seen point
            lies within this of it, m; ``inflation``: grid cells nearer than this to a seen point
            are blocked, m; ``window``: the grid spans the start and the goal plus this, m;
            ``cell``: m).
    """

    def __init__(self, config: RecoveryConfig) -> None:
        self.config = config

    def waypoint(self, start: np.ndarray, goal: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, str]:
        """Where to head for now: ``(point (2,), how)`` with ``how`` one of ``"straight"`` (the
        goal itself), ``"detour"`` (the first corner of the grid path), ``"moved"`` (the goal was
        inside the inflated obstacles: the detour leads to the nearest free cell instead) or
        ``"none"`` (no way within the window: the goal is returned)."""
        c = self.config
        start, goal = np.asarray(start, float), np.asarray(goal, float)
        pts = np.asarray(points, float).reshape(-1, 2)
        if segment_clearance(start, goal, pts) >= c.clearance:
            return goal, "straight"
        way, how = self._plan(start, goal, pts, c.window)
        if how == "none":  # the seen obstacles close the window: look wider once
            way, how = self._plan(start, goal, pts, 3.0 * c.window)
        return way, how

    def _plan(self, start: np.ndarray, goal: np.ndarray, pts: np.ndarray, window: float) -> tuple[np.ndarray, str]:
        c = self.config
        lo = np.minimum(start, goal) - window
        hi = np.maximum(start, goal) + window
        near = pts[np.all((pts >= lo - c.inflation) & (pts <= hi + c.inflation), axis=1)]
        grid = OccupancyGrid.from_points(near, lo, hi, c.inflation, c.cell)
        blocked = grid.blocked.copy()
        s = grid.cell_of(start)
        # the robot may stand inside the inflation (next to a wall): free a path out of it
        blocked[s] = False
        g = grid.cell_of(goal)
        how = "detour"
        if blocked[g]:
            free = np.argwhere(~blocked)
            k = int(np.argmin(((free - np.array(g)) ** 2).sum(1)))
            g, how = (int(free[k, 0]), int(free[k, 1])), "moved"
        cost = 1.0 + c.clearance_weight * np.clip((c.inflation + 0.2 - grid.clearance) / 0.2, 0.0, 1.0)
        cells = grid_path(OccupancyGrid(grid.origin, grid.resolution, grid.clearance, blocked, grid.inflation), s, g, cost)
        if len(cells) == 0:
            return goal, "none"
        way = grid.center_of(cells)
        way[0] = start
        if how == "detour":
            way[-1] = goal
        # the farthest point of the path in straight sight with ``sight`` clearance (else ``clearance``)
        for need in (c.sight, c.clearance):
            for k in range(len(way) - 1, 0, -1):
                if segment_clearance(start, way[k], near) >= need:
                    return way[k], how
        return way[min(1, len(way) - 1)], how


class StallMonitor:
    """Is the team still getting along the guidance path?

    Each step it is told the team's mean look-ahead point (m); the team is *stalled* when that
    point moved less than ``stall_progress`` (m) over the last ``stall_s`` (s).  The look-ahead
    point lies on the path 1.3 m beyond each robot's closest point, so it moves only when the
    robots progress along the path: a team that turns on the spot or circles does not move it.
    """

    def __init__(self, config: RecoveryConfig, dt: float) -> None:
        self.config = config
        self.n = max(1, int(round(config.stall_s / dt)))
        self.points: deque[np.ndarray] = deque(maxlen=self.n + 1)

    def update(self, point: np.ndarray) -> bool:
        """Record this step's point; True if the team is stalled."""
        self.points.append(np.asarray(point, float).copy())
        if len(self.points) <= self.n:
            return False
        return float(np.hypot(*(self.points[-1] - self.points[0]))) < self.config.stall_progress

    def clear(self) -> None:
        self.points.clear()


class ColumnFollow:
    """The recovery mode: a column along the way the leader drives.

    On :meth:`start` the robots are ordered by how far along the path direction they are; the
    first leads.  Every step each robot's trail (its positions, one every ``trail_step`` metres)
    is extended; the leader's target is its own look-ahead point (reached through the
    :class:`LocalPlanner`), and robot k's is the point of robot k-1's trail ``spacing`` metres
    (of trail) behind robot k-1 — or robot k-1 itself while that trail is shorter.  The mode
    ends when the mean look-ahead point has moved ``exit_progress`` metres since it began, or
    after ``max_s`` seconds.
    """

    def __init__(self, config: RecoveryConfig, num_robots: int) -> None:
        self.config = config
        self.trails: list[list[np.ndarray]] = [[] for _ in range(num_robots)]
        self.order: list[int] = []
        self.active = False
        self.entered_at = 0.0
        self.entry_point = np.zeros(2)

    def record(self, pos: np.ndarray) -> None:
        """Extend every robot's trail with its position ``(N, 2)`` (kept whether or not the mode is on)."""
        c = self.config
        for i, p in enumerate(np.asarray(pos, float)):
            tr = self.trails[i]
            if not tr or np.hypot(*(p - tr[-1])) >= c.trail_step:
                tr.append(p.copy())
                if len(tr) > c.trail_points:
                    del tr[0]

    def start(self, pos: np.ndarray, direction: float, t: float, lookahead_mean: np.ndarray) -> None:
        """Enter the mode: order the robots along ``direction`` (rad), the farthest first."""
        u = np.array([np.cos(direction), np.sin(direction)])
        proj = np.asarray(pos, float) @ u
        self.order = [int(i) for i in np.argsort(-proj, kind="stable")]
        self.active = True
        self.entered_at = t
        self.entry_point = np.asarray(lookahead_mean, float).copy()

    def should_exit(self, t: float, lookahead_mean: np.ndarray) -> bool:
        c = self.config
        return bool(np.hypot(*(np.asarray(lookahead_mean) - self.entry_point)) >= c.exit_progress or t - self.entered_at >= c.max_s)

    def targets(self, pos: np.ndarray) -> dict[int, np.ndarray | None]:
        """Each follower's target (m); the leader's is None (the caller sends it along the path)."""
        c = self.config
        out: dict[int, np.ndarray | None] = {self.order[0]: None}
        for a, b in zip(self.order[:-1], self.order[1:]):
            tr = self.trails[a]
            target = pos[a]
            along = 0.0
            prev = pos[a]
            for q in reversed(tr):  # walk back along a's trail
                along += float(np.hypot(*(prev - q)))
                prev = q
                if along >= c.spacing:
                    target = q
                    break
            out[b] = np.asarray(target, float).copy()
        return out
