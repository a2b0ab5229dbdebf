"""``TeamSpec``: what the env tells a controller about itself at reset.

A policy may read this in advance — it is the robot's datasheet and the team's shared
configuration, not the map: agent names, robot radius and limits, control period, sensor
geometry, the observation layout and the formation library.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .actions import action_to_command, command_to_action
from .formations import FormationLibrary
from .observations import ObservationLayout
from .sensors import DepthCameraConfig, LidarConfig

__all__ = ["TeamSpec"]


@dataclass(frozen=True)
class TeamSpec:
    """Static facts about the team and its sensors.

    Attributes:
        agents: agent names in index order (``robot_0`` ...).
        radius: robot radius, m.
        v_max: forward speed limit, m/s (v in [0, v_max]).
        w_max: turn-rate limit, rad/s.
        dt: control period, s.
        lidar: lidar configuration; ``lidar_offsets`` its ray angles from the heading, rad.
        depth: depth-camera configuration; ``depth_offsets`` likewise.
        layout: the observation layout (``layout.decode(obs)`` gives named fields).
        library: the formation library for this team size.
        start_formation: name of the formation the team starts in.
        goal_radius: every robot within this distance of the goal ends the episode, m.
        lookahead: distance of the look-ahead point along the guidance path, m.
        scenario: scenario name.
    """

    agents: tuple[str, ...]
    radius: float
    v_max: float
    w_max: float
    dt: float
    lidar: LidarConfig
    lidar_offsets: np.ndarray
    depth: DepthCameraConfig
    depth_offsets: np.ndarray
    layout: ObservationLayout
    library: FormationLibrary
    start_formation: str
    goal_radius: float
    lookahead: float
    scenario: str

    @property
    def num_robots(self) -> int:
        return len(self.agents)

    def teammates_of(self, agent: str) -> list[str]:
        """Agent names in the order of ``agent``'s ``teammates`` block."""
        return [a for a in self.agents if a != agent]

    def action_from_command(self, v: np.ndarray | float, w: np.ndarray | float) -> np.ndarray:
        """Normalised action(s) ``(..., 2)`` in [-1, 1] for unicycle commands (m/s, rad/s)."""
        return command_to_action(v, w, self.v_max, self.w_max)

    def command_from_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unicycle commands ``(v, w)`` for normalised actions ``(..., 2)`` (clipped to [-1, 1])."""
        return action_to_command(action, self.v_max, self.w_max)
