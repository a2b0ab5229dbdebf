"""What a frame of an episode shows: :class:`FrameSnapshot`, taken by ``env.snapshot()``.

The renderer (:mod:`deform_env.rendering`), the figures (:mod:`deform_env.figures`) and the
video writer (:mod:`deform_env.video`) draw snapshots, never the env itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .scenarios import Scenario

__all__ = ["FrameSnapshot", "ROBOT_COLORS", "snapshot_of"]

#: robot i is drawn in ``ROBOT_COLORS[i % 10]`` (RGB), in frames and figures alike
ROBOT_COLORS = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
]
_OBSTACLE = (70, 70, 70)
_BACKGROUND = (255, 255, 255)
_PATH = (150, 190, 255)
_GOAL = (40, 170, 60)
_TEXT = (20, 20, 20)


@dataclass(frozen=True)
class FrameSnapshot:
    """What one frame (or an episode figure) shows, taken from the env by ``env.snapshot()``.

    Attributes:
        scenario: the world (obstacles, bounds, name).
        path: ``(P, 2)`` guidance path points, m.
        goal: ``(2,)`` the goal, m; goal_radius: the arrival radius, m.
        radius: robot radius, m.
        positions: ``(N, 2)`` m; headings: ``(N,)`` rad.
        lookahead: ``(N, 2)`` each robot's look-ahead point, m.
        intended: ``(N, 2)`` the policy's formation target in robot order, or None.
        lidar, depth: ``(ranges (N, R), ray offsets (R,))`` when rays are drawn, else None.
        trajectory: ``(T, N, 3)`` x, y, heading of every step so far (``env.snapshot()``), or of
            the last steps a frame's trails need (``env.render()``).
        dt: control period, s; steps: steps taken.
        formation: the policy's formation name, else the library shape closest to the team.
        modes: per robot, the policy's mode (``"formation"``, ``"avoidance"``, ``"recovery"``),
            or None when the policy reports none.
        collisions: collision events so far (obstacle and teammate).
        min_pair_distance: the smallest centre distance between two robots now, m.
    """

    scenario: Scenario
    path: np.ndarray
    goal: np.ndarray
    goal_radius: float
    radius: float
    positions: np.ndarray
    headings: np.ndarray
    lookahead: np.ndarray
    intended: np.ndarray | None
    lidar: tuple[np.ndarray, np.ndarray] | None
    depth: tuple[np.ndarray, np.ndarray] | None
    trajectory: np.ndarray
    dt: float
    steps: int
    formation: str = ""
    modes: tuple[str, ...] | None = None
    collisions: int = 0
    min_pair_distance: float = float("inf")

    @property
    def time(self) -> float:
        """Simulated time, s."""
        return self.steps * self.dt


def snapshot_of(source: Any) -> FrameSnapshot:
    """A :class:`FrameSnapshot` itself, or the snapshot of an env."""
    return source if isinstance(source, FrameSnapshot) else source.snapshot()


