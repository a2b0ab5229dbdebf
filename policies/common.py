"""Parts every controller of the project shares: what a team knows, and how a unicycle follows.

No controller sees the map; these are built from the observations and the team broadcast only.

==============================  ================================================================
part                            what it is
==============================  ================================================================
:class:`TeamView`               the decoded observation vectors of the live robots: own pose,
                                teammates' poses (the broadcast the paper assumes), look-ahead
                                points, goal, ray ranges
:class:`ObstacleMemory`         the obstacle points the team's depth cameras have seen, one per
                                ``cell``-metre grid cell (the latest hit in that cell, so widths
                                are not quantised); a cell not seen again for ``memory_s`` is
                                forgotten.  The authors keep a persistent 0.1 m occupancy map
                                per robot; here the team shares one, as its broadcast allows
:func:`ray_points`              world-frame hit points of rays with a return
:func:`local_obstacles`         what each robot knows near it: its lidar hits (minus teammates)
                                plus the memory, and its clearance
:class:`VirtualStructure`       a fixed shape carried along the guidance path (robot i, slot i)
:func:`mean_heading`            the circular mean of headings
:func:`heading_error`           the wrapped angle from a heading to a direction
:func:`turn_rate`               a proportional turn command, saturated
==============================  ================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deform_env.geometry import rotate, wrap_angle
from deform_env.spec import TeamSpec

__all__ = [
    "TeamView", "ObstacleMemory", "MEMORY_CELL", "MEMORY_S", "ray_points", "local_obstacles", "VirtualStructure",
    "mean_heading", "heading_error", "turn_rate", "path_direction",
]

#: resolution of the obstacle memory, m (the authors' occupancy map: 0.1 m)
MEMORY_CELL = 0.1
#: a memory cell not seen again for this long is forgotten, s (ours)
MEMORY_S = 30.0


def mean_heading(headings: np.ndarray) -> float:
    """The circular mean of ``headings (N,)``, rad."""
    return float(np.arctan2(np.sin(headings).mean(), np.cos(headings).mean()))


def heading_error(direction: np.ndarray, heading: float) -> float:
    """The angle (rad, wrapped to [-pi, pi)) from ``heading`` to the direction of the vector ``direction (2,)``."""
    return float(wrap_angle(np.arctan2(direction[1], direction[0]) - heading))


def path_direction(view: TeamView, lookahead: float, last_heading: float | None) -> tuple[bool, np.ndarray, float]:
    """Where the team is heading along the guidance path: ``(near_goal, ahead, heading)``.

    ``ahead (2,)`` is the team's mean look-ahead point (m); ``near_goal`` says the look-ahead
    points have reached the goal and the centroid is within ``lookahead`` of it (the last
    stretch); ``heading`` (rad) is the direction from the centroid to ``ahead``, kept at
    ``last_heading`` on the last stretch or while that direction is shorter than 0.2 m.
    """
    centre, ahead = view.pos.mean(axis=0), view.lookahead.mean(axis=0)
    near_goal = np.linalg.norm(view.goal - ahead) < 1e-3 and np.linalg.norm(view.goal - centre) < lookahead
    d = ahead - centre
    if last_heading is None or (not near_goal and np.hypot(*d) > 0.2):
        return bool(near_goal), ahead, float(np.arctan2(d[1], d[0]))
    return bool(near_goal), ahead, last_heading


def turn_rate(error: float, gain: float, w_max: float) -> float:
    """``gain * error`` saturated to ``[-w_max, w_max]``, rad/s."""
    return float(np.clip(gain * error, -w_max, w_max))


@dataclass
class TeamView:
    """The decoded observations of the live robots, in agent order.

    Attributes:
        agents: agent names.
        pos: ``(N, 2)`` positions, m.
        heading: ``(N,)`` headings, rad.
        vel: ``(N, 2)`` measured (v, w).
        lookahead: ``(N, 2)`` look-ahead points.
        goal: ``(2,)`` the team goal.
        lidar: ``(N, L)`` lidar ranges; depth: ``(N, D)`` depth ranges.
    """

    agents: list[str]
    pos: np.ndarray
    heading: np.ndarray
    vel: np.ndarray
    lookahead: np.ndarray
    goal: np.ndarray
    lidar: np.ndarray
    depth: np.ndarray

    @staticmethod
    def decode(spec: TeamSpec, observations: dict[str, np.ndarray]) -> TeamView:
        agents = [a for a in spec.agents if a in observations]
        f = spec.layout.decode(np.stack([observations[a] for a in agents]).astype(np.float64))
        return TeamView(
            agents=agents,
            pos=f["pose"][:, :2].copy(),
            heading=f["pose"][:, 2].copy(),
            vel=f["velocity"].copy(),
            lookahead=f["lookahead"].copy(),
            goal=f["goal"][0].copy(),
            lidar=f["lidar"].copy(),
            depth=f["depth"].copy(),
        )


def ray_points(pos: np.ndarray, heading: np.ndarray, ranges: np.ndarray, offsets: np.ndarray, range_max: float | np.ndarray) -> np.ndarray:
    """World-frame hit points ``(K, 2)`` of every ray with a return (``range < range_max``;
    ``range_max`` one value, or one per ray ``(R,)``), robot by robot in ray order."""
    ang = heading[:, None] + offsets[None, :]
    hit = ranges < range_max - 1e-4
    pts = pos[:, None, :] + ranges[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    return pts[hit]


class ObstacleMemory:
    """Obstacle cells seen by the team: the latest hit point in each cell and when it was seen.

    Points are kept in numpy arrays in the order their cells were first seen (deterministic for
    a deterministic episode), so queries cost no sorting.

    Args:
        cell: grid resolution, m.
        memory_s: forget a cell not seen for this long, s.
    """

    def __init__(self, cell: float = MEMORY_CELL, memory_s: float = MEMORY_S) -> None:
        self.cell, self.memory_s = cell, memory_s
        self.clear()

    def clear(self) -> None:
        self._index: dict[tuple[int, int], int] = {}
        self._pts = np.zeros((0, 2))
        self._t = np.zeros(0)

    def add(self, points: np.ndarray, t: float) -> None:
        """Record hit points ``(K, 2)`` seen at time ``t`` (s)."""
        pts = np.asarray(points, float).reshape(-1, 2)
        if len(pts) == 0:
            return
        keys = np.floor(pts / self.cell).astype(np.int64)
        new_pts = []
        idx = np.empty(len(pts), np.int64)
        n0 = len(self._t)
        for m, k in enumerate(map(tuple, keys)):
            i = self._index.get(k)
            if i is None:
                i = n0 + len(new_pts)
                self._index[k] = i
                new_pts.append(pts[m])
            idx[m] = i
        if new_pts:
            self._pts = np.vstack([self._pts, np.asarray(new_pts)])
            self._t = np.concatenate([self._t, np.full(len(new_pts), t)])
        self._pts[idx] = pts  # the latest hit in each cell
        self._t[idx] = t

    def forget(self, t: float) -> None:
        """Drop cells last seen more than ``memory_s`` before ``t``."""
        if len(self._t) == 0 or t - self._t.min() <= self.memory_s:
            return
        keep = t - self._t <= self.memory_s
        old_keys = sorted(self._index, key=self._index.get)
        self._pts, self._t = self._pts[keep], self._t[keep]
        self._index = {k: i for i, k in enumerate(k for k, kp in zip(old_keys, keep) if kp)}

    def observe(self, spec: TeamSpec, view: TeamView, t: float) -> None:
        """One step: add the team's depth-camera hits (if the team has cameras), then forget
        what has not been seen again for ``memory_s``."""
        if spec.layout.depth_rays:
            self.add(ray_points(view.pos, view.heading, view.depth, spec.depth_offsets, spec.depth.range_max), t)
        self.forget(t)

    def points(self) -> np.ndarray:
        """The remembered points ``(K, 2)``."""
        return self._pts

    def near(self, center: np.ndarray, radius: float) -> np.ndarray:
        """Remembered points within ``radius`` of ``center``."""
        pts = self._pts
        if len(pts) == 0:
            return pts
        d2 = ((pts - np.asarray(center)) ** 2).sum(1)
        return pts[d2 <= radius * radius]

    def __len__(self) -> int:
        return len(self._t)


def local_obstacles(spec: TeamSpec, view: TeamView, memory: ObstacleMemory, radius: float = 1.5) -> tuple[np.ndarray, list[np.ndarray]]:
    """What each robot knows of the obstacles near it.

    Robot i's points are its own lidar hits (minus the hits on teammates, recognised from the
    broadcast positions) plus the shared memory's points within ``radius`` m.

    Returns:
        ``(clearance (N,), points)``: the distance from each robot's centre to its nearest point
        (inf if none), m, and the list of each robot's ``(K_i, 2)`` points.
    """
    n = len(view.agents)
    out = np.full(n, np.inf)
    pts_all = []
    for i in range(n):
        pts = ray_points(view.pos[i : i + 1], view.heading[i : i + 1], view.lidar[i : i + 1], spec.lidar_offsets, spec.lidar.range_max)
        others = np.delete(view.pos, i, axis=0)
        if len(pts) and len(others):
            d = np.min(np.linalg.norm(pts[:, None] - others[None], axis=-1), axis=1)
            pts = pts[d > spec.radius + 0.05]
        mem = memory.near(view.pos[i], radius)
        pts = np.vstack([pts, mem]) if len(mem) else pts
        pts_all.append(pts)
        if len(pts):
            out[i] = float(np.min(np.linalg.norm(pts - view.pos[i], axis=1)))
    return out, pts_all


class VirtualStructure:
    """Slot positions of a fixed shape moving with the team (the formation-keeping baselines).

    The nominal shape (the team's starting formation, or a commanded one) is centred on the
    team's mean look-ahead point — the goal on the last stretch — and turned to the path
    direction (the direction from the team's centroid to that point, updated while it is longer
    than 0.2 m).  With ``hold=True`` (Table II) it stays where the team started, facing the
    team's mean heading.  Robot i keeps slot i.

    Args:
        spec: the team spec (library, look-ahead distance).
        shape: library formation name.
        hold: keep the shape at the starting centroid instead of moving along the path.
    """

    def __init__(self, spec: TeamSpec, shape: str, hold: bool = False) -> None:
        self.spec = spec
        self.shape = spec.library[shape].name
        slots = spec.library[self.shape].slots
        self.nominal = slots - slots.mean(axis=0)  # (N, 2), centred
        self.hold = hold
        self.heading: float | None = None
        self._anchor: np.ndarray | None = None

    def slots(self, view: TeamView) -> np.ndarray:
        """This step's slot positions ``(N, 2)``, m (robot i's is row i)."""
        if self.hold:
            if self._anchor is None:
                self._anchor = view.pos.mean(axis=0)
                self.heading = mean_heading(view.heading)
            return self._anchor + rotate(self.nominal, self.heading)
        near_goal, ahead, self.heading = path_direction(view, self.spec.lookahead, self.heading)
        return (view.goal if near_goal else ahead) + rotate(self.nominal, self.heading)

    def target(self, slots: np.ndarray) -> dict:
        """The ``intended_formation()`` record for these slots."""
        return {"name": self.shape, "heading": self.heading, "positions": np.asarray(slots).copy()}
