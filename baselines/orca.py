"""Virtual structure + ORCA (registry key ``orca``): what people use when they want a team to
hold a shape loosely and never collide.

* **Virtual structure**: the nominal starting formation, with fixed slots (robot i, slot i),
  centred on the team's mean look-ahead point (the goal on the last stretch) and oriented along
  the path.  Each robot's preferred velocity points at its slot, at ``min(v_max, k_slot d)``.
* **ORCA** (van den Berg et al.; RVO2 2.0 through the ``pyrvo`` package, Apache-2.0): every
  step a fresh simulator holds the robots (radius + ``radius_margin``, their measured velocity
  vectors) and the obstacle points the team knows within ``obstacle_range`` of a robot (its
  lidar and the depth-camera memory), each a small square of side ``cell``; one ``do_step``
  gives each robot the collision-free velocity closest to its preferred one.
* **Unicycle tracking** of the ORCA velocity: turn towards it (``k_turn``), drive at its speed
  times ``max(0, cos(heading error))``; the radius margin covers the tracking error (the
  usual practice for differential-drive robots short of NH-ORCA).

No shape logic: in a passage narrower than the formation the slots fall inside the walls and
ORCA squeezes the robots through as it can, so the formation degrades instead of switching.

Tuning (ours, ``open`` and ``corridor`` seeds 0-2): time horizons 2 s (robots) and 1 s
(obstacles), neighbour distance 2 m, radius margin 0.04 m, k_slot 0.5 /s.  ``pyrvo`` is
installed with its declared dependency ``ir-sim`` (not otherwise used); it imports and runs
without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from deform_env.policy import Policy
from deform_env.spec import TeamSpec
from deform_policies.common import ObstacleMemory, TeamView, VirtualStructure, heading_error, local_obstacles, turn_rate

__all__ = ["OrcaConfig", "orca_velocities", "OrcaPolicy"]


@dataclass(frozen=True)
class OrcaConfig:
    """Attributes:
    neighbor_dist: ORCA's neighbour search distance, m.
    max_neighbors: ORCA's neighbour count.
    time_horizon: s (other robots).
    time_horizon_obst: s (obstacles).
    radius_margin: added to the robot radius, m.
    k_slot: preferred speed gain towards the slot, 1/s.
    k_turn: tracker turn gain, (rad/s) per rad.
    obstacle_range: obstacle points within this distance of a robot are given to ORCA, m.
    cell: side of the square standing for one obstacle point, m.
    """

    neighbor_dist: float = 2.0
    max_neighbors: int = 10
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0
    radius_margin: float = 0.04
    k_slot: float = 0.5
    k_turn: float = 2.0
    obstacle_range: float = 0.7
    cell: float = 0.06


def orca_velocities(
    positions: np.ndarray, velocities: np.ndarray, preferred: np.ndarray, obstacles: np.ndarray, radius: float, v_max: float, dt: float, cfg: OrcaConfig
) -> np.ndarray:
    """One ORCA step (RVO2): collision-free velocities ``(N, 2)`` closest to ``preferred (N, 2)``.

    Args:
        positions, velocities: ``(N, 2)`` robot positions (m) and velocity vectors (m/s).
        obstacles: ``(M, 2)`` obstacle points, each a square of side ``cfg.cell``.
        radius: robot radius used by ORCA, m.
    """
    import pyrvo

    sim = pyrvo.RVOSimulator(dt, cfg.neighbor_dist, cfg.max_neighbors, cfg.time_horizon, cfg.time_horizon_obst, radius, v_max)
    for p, v, pref in zip(positions, velocities, preferred):
        k = sim.add_agent([float(p[0]), float(p[1])])
        sim.set_agent_velocity(k, [float(v[0]), float(v[1])])
        sim.set_agent_pref_velocity(k, [float(pref[0]), float(pref[1])])
    h = cfg.cell / 2
    for x, y in np.asarray(obstacles, float).reshape(-1, 2):
        sim.add_obstacle([[x - h, y - h], [x + h, y - h], [x + h, y + h], [x - h, y + h]])  # counter-clockwise
    sim.process_obstacles()
    sim.do_step()
    out = np.empty((len(positions), 2))
    for k in range(len(positions)):
        v = sim.get_agent_velocity(k)
        out[k] = v.x, v.y
    return out


class OrcaPolicy(Policy):
    """Virtual structure + ORCA (see the module docstring).

    Args:
        config: ORCA and tracking parameters.
        target_formation: form and hold this formation around the starting centroid instead of
            navigating (the convergence experiments of Table II).
    """

    def __init__(self, config: OrcaConfig = OrcaConfig(), target_formation: str | None = None) -> None:
        self.config = config
        self.target_formation = target_formation
        self.spec: TeamSpec | None = None

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.spec = spec
        self.structure = VirtualStructure(spec, self.target_formation or spec.start_formation, hold=self.target_formation is not None)
        self.memory = ObstacleMemory()
        self.t = 0.0
        self._target: dict | None = None

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        spec, c = self.spec, self.config
        if spec is None:
            raise RuntimeError("OrcaPolicy.act() before reset(spec)")
        view = TeamView.decode(spec, observations)
        self.memory.observe(spec, view, self.t)
        _, pts = local_obstacles(spec, view, self.memory, c.obstacle_range)
        known = [p[np.linalg.norm(p - view.pos[i], axis=1) <= c.obstacle_range] for i, p in enumerate(pts) if len(p)]
        obstacles = np.unique(np.round(np.vstack(known) / 0.1).astype(int), axis=0) * 0.1 if known and sum(map(len, known)) else np.zeros((0, 2))
        slots = self.structure.slots(view)
        err = slots - view.pos
        dist = np.linalg.norm(err, axis=1)
        speed = np.minimum(spec.v_max, c.k_slot * dist)
        pref = np.where(dist[:, None] > 1e-6, err / np.maximum(dist, 1e-9)[:, None] * speed[:, None], 0.0)
        vel = view.vel[:, :1] * np.column_stack([np.cos(view.heading), np.sin(view.heading)])
        v_orca = orca_velocities(view.pos, vel, pref, obstacles, spec.radius + c.radius_margin, spec.v_max, spec.dt, c)
        out = {}
        for i, agent in enumerate(view.agents):
            s = float(np.hypot(*v_orca[i]))
            if s < 1e-3:
                out[agent] = spec.action_from_command(0.0, 0.0)
                continue
            e = heading_error(v_orca[i], view.heading[i])
            out[agent] = spec.action_from_command(min(spec.v_max, s * max(0.0, np.cos(e))), turn_rate(e, c.k_turn, spec.w_max))
        self.t += spec.dt
        self._target = self.structure.target(slots)
        return out

    def intended_formation(self) -> dict | None:
        """The virtual structure's slots (fixed assignment)."""
        return self._target

    def formation_history(self) -> list[str]:
        return [] if self.spec is None else [self.structure.shape]
