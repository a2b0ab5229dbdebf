"""Per-episode bookkeeping of the env: effort, arrivals, safety time and the formation errors.

:class:`EpisodeLog` is fed once per control step by the env and adds its part of
``infos[agent]["episode"]`` on the last step:

* ``makespan`` / ``flowtime`` — the last / the sum of the robots' first arrivals within the goal
  radius (s; successful arrivals only);
* ``control_effort`` = mean over robots of the integral of v^2 + w^2; ``total_turning`` = of
  |w|; ``rms_dv``, ``rms_dw`` — RMS rates of change of the commands (smoothness);
* ``time_below_d_safe`` — time some pair of robots was closer than 0.3 m (centres);
* ``path_length_ratio`` — mean robot path length over the guidance path length;
* the time-averaged errors of :class:`~deform_env.metrics.EpisodeMetrics` (sampled every 0.5 s)
  against three targets: the policy's own (``env.set_intended_formation``), the nominal
  starting formation (robot i in slot i, turned to the team's heading), and the *oracle*: the
  widest library formation that fits the true free width at the team's position, measured on
  the ground-truth map across the guidance path, oriented along it, labelled by an optimal
  assignment; ``oracle_formations`` is the sequence of oracle shapes.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from .formations import FormationLibrary, mean_heading
from .geometry import ObstacleSet, cast_rays
from .guidance import GuidancePath
from .metrics import EpisodeMetrics, rotate_to

__all__ = ["EpisodeLog"]

#: the centre distance below which a pair counts as closer than d_safe, m (Table I)
D_SAFE = 0.3


class EpisodeLog:
    """Accumulates one episode (see module docstring)."""

    def __init__(
        self,
        library: FormationLibrary,
        start_formation: str,
        goal_radius: float,
        radius: float,
        dt: float,
        obstacles: ObstacleSet,
        path: GuidancePath,
    ) -> None:
        self.library, self.goal_radius, self.radius, self.dt = library, goal_radius, radius, dt
        self.obstacles, self.path = obstacles, path
        self.nominal_slots = library[start_formation].slots
        self.metrics = EpisodeMetrics()
        self.effort = np.zeros(4)  # integral of v^2 + w^2, integral of |w|, sum dv^2, sum dw^2
        self.last_cmd: np.ndarray | None = None
        self.arrival = np.full(library.num_robots, np.nan)
        self.below_safe = 0
        self.steps = 0
        self.oracle_formations: list[str] = []

    def record(self, steps: int, v: np.ndarray, w: np.ndarray, p: np.ndarray, h: np.ndarray, facts: dict, own: np.ndarray | None) -> None:
        """One control step: commands (m/s, rad/s), positions, headings, the env's facts, own target."""
        dt = self.dt
        self.steps = steps
        self.effort[0] += float(np.mean(v**2 + w**2)) * dt
        self.effort[1] += float(np.mean(np.abs(w))) * dt
        cmd = np.column_stack([v, w])
        if self.last_cmd is not None:
            d = (cmd - self.last_cmd) / dt
            self.effort[2] += float(np.mean(d[:, 0] ** 2))
            self.effort[3] += float(np.mean(d[:, 1] ** 2))
        self.last_cmd = cmd
        t = steps * dt
        new = np.isnan(self.arrival) & (facts["goal_dist"] <= self.goal_radius)
        self.arrival[new] = t
        self.below_safe += int(facts["robot_clearance"].min() + 2 * self.radius < D_SAFE)
        if t + 1e-9 < self.metrics._next:
            return
        heading = float(mean_heading(np.ascontiguousarray(h, dtype=np.float64)))
        nominal = rotate_to(self.nominal_slots, heading)
        own = own if own is not None and len(own) == len(p) else None
        self.metrics.record(t, p, own, nominal, self.oracle_target(p))

    def oracle_target(self, p: np.ndarray) -> np.ndarray:
        """Target positions ``(N, 2)`` in robot order of the oracle formation at the team's position."""
        c = p.mean(axis=0)
        s = float(self.path.project(c[None], None, 0.0, 0.0)[0])
        a, b = self.path.point_at(max(0.0, s - 0.2)), self.path.point_at(min(self.path.length, s + 0.2))
        tangent = float(np.arctan2(*(b - a)[::-1])) if np.hypot(*(b - a)) > 1e-9 else 0.0
        q = self.path.point_at(s)
        hits, _ = cast_rays(self.obstacles, q[None], np.array([[tangent + np.pi / 2, tangent - np.pi / 2]]), 20.0)
        width = float(np.minimum(hits[0], 20.0).sum())
        form = self.library.widest_fitting(width, clearance=2 * self.radius + 0.04)
        if not self.oracle_formations or self.oracle_formations[-1] != form.name:
            self.oracle_formations.append(form.name)
        slots = rotate_to(form.slots, tangent)
        cent = slots - slots.mean(axis=0) + c
        _, cols = linear_sum_assignment(((p[:, None] - cent[None]) ** 2).sum(-1))
        return cent[cols]

    def summary(self, reached: bool, mean_path_length: float) -> dict:
        """The episode entries this log contributes."""
        n = max(1, self.steps - 1)
        return {
            "path_length_ratio": float(mean_path_length / max(self.path.length, 1e-9)),
            "makespan": float(np.nanmax(self.arrival)) if reached else None,
            "flowtime": float(np.nansum(self.arrival)) if reached else None,
            "control_effort": float(self.effort[0]),
            "total_turning": float(self.effort[1]),
            "rms_dv": float(np.sqrt(self.effort[2] / n)),
            "rms_dw": float(np.sqrt(self.effort[3] / n)),
            "time_below_d_safe": self.below_safe * self.dt,
            "oracle_formations": list(self.oracle_formations),
            **self.metrics.summary(),
        }
