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

__all__ = ["TeamView", "ObstacleMemory", "ray_points"]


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
    """Obstacle cells seen by the team, with the time each was last seen.

    Args:
        cell: grid resolution, m.
        memory_s: forget a cell not seen for this long, s.
    """

    def __init__(self, cell: float = 0.1, memory_s: float = 30.0) -> None:
        self.cell, self.memory_s = cell, memory_s
        self._seen: dict[tuple[int, int], tuple[float, float, float]] = {}
        self._cache: tuple[float, np.ndarray] | None = None

    def clear(self) -> None:
        self._seen.clear()
        self._cache = None

    def add(self, points: np.ndarray, t: float) -> None:
        """Record hit points ``(K, 2)`` seen at time ``t`` (s)."""
        if len(points) == 0:
            return
        pts = np.asarray(points, float)
        keys = np.floor(pts / self.cell).astype(np.int64)
        for k, p in zip(map(tuple, keys), pts):
            self._seen[k] = (float(p[0]), float(p[1]), t)
        self._cache = None

    def forget(self, t: float) -> None:
        """Drop cells last seen more than ``memory_s`` before ``t``."""
        old = [k for k, v in self._seen.items() if t - v[2] > self.memory_s]
        for k in old:
            del self._seen[k]
        if old:
            self._cache = None

    def points(self) -> np.ndarray:
        """The remembered points ``(K, 2)``, in cell order (so the order is deterministic)."""
        if self._cache is None:
            if self._seen:
                pts = np.array([self._seen[k][:2] for k in sorted(self._seen)], dtype=np.float64)
            else:
                pts = np.zeros((0, 2))
            self._cache = (0.0, pts)
        return self._cache[1]

    def near(self, center: np.ndarray, radius: float) -> np.ndarray:
        """Remembered points within ``radius`` of ``center``."""
        pts = self.points()
        if len(pts) == 0:
            return pts
        d2 = ((pts - np.asarray(center)) ** 2).sum(1)
        return pts[d2 <= radius * radius]

    def __len__(self) -> int:
        return len(self._seen)
