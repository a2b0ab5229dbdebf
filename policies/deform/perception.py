"""What the expert knows of the world: the team broadcast and an obstacle memory built from rays.

The expert never sees the map.  :class:`TeamView` decodes the observation vectors (own pose,
teammates' poses — the broadcast the paper assumes — look-ahead points, goal, ray ranges).
:class:`ObstacleMemory` keeps the obstacle points the team's depth cameras have seen, one per
``cell``-metre grid cell — the latest hit in that cell, so widths are not quantised — (the
authors keep a persistent 0.1 m occupancy map per robot; here the team shares one, as its
broadcast allows), and forgets a cell not seen again for ``memory_s`` seconds, so obstacles that leave the camera's field of view are not forgotten at once.  Rays
with no return (``range_max``) add nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deform_env.spec import TeamSpec

__all__ = ["TeamView", "ObstacleMemory", "ray_points", "local_obstacles"]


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
    def decode(spec: TeamSpec, observations: dict[str, np.ndarray]) -> "TeamView":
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


def ray_points(pos: np.ndarray, heading: np.ndarray, ranges: np.ndarray, offsets: np.ndarray, range_max: float) -> np.ndarray:
    """World-frame hit points ``(K, 2)`` of every ray with a return (``range < range_max``)."""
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

    def __init__(self, cell: float = 0.1, memory_s: float = 30.0) -> None:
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

    def observe(self, spec: TeamSpec, view: "TeamView", t: float) -> None:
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
