"""Everything the env keeps about the running episode, in one place.

:class:`EpisodeLog` is started by ``env.reset`` and fed once per control step by ``env.step``;
it holds the per-robot counters the infos report (collision events, clipped actions, returns),
the trajectory, the observed formation sequence and the time-sampled formation errors, and it
writes ``infos[agent]["episode"]`` on the last step (:meth:`EpisodeLog.summary`):

* outcome: ``success`` (every robot within the goal radius, no collision, not truncated),
  ``reached_goal``, ``truncated``, ``steps``, ``time`` (s), collision events by kind;
* safety: ``min_obstacle_clearance`` / ``min_robot_clearance`` (gaps, m), ``time_below_d_safe``
  (time some pair of robots was closer than d_safe = 0.3 m, centre to centre; Table I),
  ``min_pair_distance`` (the closest two robots came, centre to centre, m, over the steps) and
  ``min_pair_distance_settled`` (the same after the first ``SETTLE_S`` = 2 s, which a start
  placement closer than d_safe may need to open up);
* ``makespan`` / ``flowtime`` — the last / the sum of the robots' first arrivals within the goal
  radius (s; successful arrivals only);
* effort: ``control_effort`` = mean over robots of the integral of v^2 + w^2; ``total_turning``
  = of |w|; ``rms_dv``, ``rms_dw`` — RMS rates of change of the commands (smoothness);
* paths: ``mean_path_length``, ``guidance_path_length`` and their ratio;
* shape: ``mean_shape_error`` (label-free error to the closest library shape, m),
  ``formations`` (the library shapes the team was seen holding for 2 s) and
  ``formation_switches``;
* the time-averaged errors of :class:`~deform_env.metrics.EpisodeMetrics` (sampled every 0.5 s)
  against three targets: the policy's own (``env.set_intended_formation``), the nominal
  starting formation (robot i in slot i, turned to the team's heading), and the *oracle*: the
  widest library formation that fits the true free width at the team's position, measured on
  the ground-truth map across the guidance path, oriented along it, labelled by an optimal
  assignment; ``oracle_formations`` is the sequence of oracle shapes.

:class:`ShapeObserver` names the library shape closest to the team each step (a fact of the
observation step, used by the reward) and keeps the sequence of shapes held for 2 s.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from .formations import FormationLibrary, closest_label_free, warm_start
from .geometry import ObstacleSet
from .guidance import GuidancePath
from .kernels import D_SAFE, SETTLE_S
from .kernels import least_two as _least_two
from .kernels import oracle_fit as _oracle_fit
from .kernels import oracle_path as _oracle_path
from .kernels import record as _record_kernel
from .kernels import sample_targets as _sample_targets
from .label_free import _unique_assignment
from .metrics import EpisodeMetrics

__all__ = ["EpisodeLog", "ShapeObserver", "D_SAFE", "SETTLE_S"]

#: a shape must be the closest for this many steps (2 s) to enter the observed formation sequence
FORMATION_HOLD = 20
#: and fit it this well (label-free RMS error, m)
FORMATION_FIT = 0.3


class ShapeObserver:
    """The library shape closest to the team, step by step, and the sequence of shapes held.

    Libraries of up to 8 shapes are scanned in full every step.  Larger ones (N > 8) are
    scanned in full every 10 steps; in between only the last closest shape and its two
    neighbours in width order are evaluated (the shape changes slowly), which keeps the
    O(N^3) assignments affordable for N = 50; and each shape's assignment starts from its
    last one (the warm start of :func:`~deform_env.formations.closest_label_free`).
    """

    def __init__(self, library: FormationLibrary, start_formation: str) -> None:
        self.library = library
        self.closest: int | None = None
        self.run = (start_formation, FORMATION_HOLD)
        self.sequence: list[str] = [start_formation]
        self._warm: tuple[np.ndarray, np.ndarray] | None = None

    def candidates(self, step: int) -> np.ndarray:
        """Indices of the library shapes whose errors :meth:`take` needs at ``step``."""
        lib = self.library
        last = self.closest
        if len(lib) <= 8 or last is None or step % 10 == 0:
            return np.arange(len(lib))
        return np.array([j for j in (last - 1, last, last + 1) if 0 <= j < len(lib)], np.int64)

    def take(self, errors: np.ndarray, cand: np.ndarray) -> tuple[str, float]:
        """Name and label-free error (m) of the closest shape, given the errors ``(len(cand),)``
        of the :meth:`candidates`; updates the sequence."""
        j = int(np.argmin(errors))
        return self.take_closest(j, float(errors[j]), cand)

    def take_closest(self, j: int, err: float, cand: np.ndarray) -> tuple[str, float]:
        """:meth:`take` given the closest candidate already: ``cand[j]``, with error ``err`` (m)
        (:func:`~deform_env.formations.closest_label_free`)."""
        k = int(cand[j])
        self.closest = k
        name = self.library.formations[k].name
        prev, count = self.run
        count = count + 1 if name == prev and err <= FORMATION_FIT else (1 if err <= FORMATION_FIT else 0)
        self.run = (name, count)
        if count >= FORMATION_HOLD and self.sequence[-1] != name:
            self.sequence.append(name)
        return name, err

    def search(self, step: int, num_robots: int) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
        """The arguments of the closest-shape search at ``step`` for a team of ``num_robots``:
        ``(candidates, first, duals, cols)`` as :func:`~deform_env.formations.closest_label_free`
        takes them (``first``: the last closest shape, -1 for none; ``duals``, ``cols``: the
        warm start, updated in place by the search).  Pass its result to :meth:`take_closest`."""
        if self._warm is None or self._warm[0].shape[1] != num_robots:
            self._warm = warm_start(len(self.library), num_robots)
        return self.candidates(step), -1 if self.closest is None else self.closest, self._warm[0], self._warm[1]

    def observe(self, positions: np.ndarray, heading: float, step: int) -> tuple[str, float]:
        """Name and label-free error (m) of the closest shape at ``step``; updates the sequence."""
        cand, first, duals, cols = self.search(step, len(positions))
        j, err = closest_label_free(positions, self.library, cand, heading, first, (duals, cols))
        return self.take_closest(j, err, cand)


class EpisodeLog:
    """The running episode's bookkeeping (see the module docstring).

    Args:
        library: the team's formation library.
        start_formation: the formation the team starts in.
        goal_radius: arrival radius, m.
        radius: robot radius, m.
        dt: control period, s.
        obstacles: the ground-truth map (for the oracle target only).
        path: the guidance path.
        positions: ``(N, 2)`` start positions, m; headings: ``(N,)`` start headings, rad.
    """

    def __init__(
        self,
        library: FormationLibrary,
        start_formation: str,
        goal_radius: float,
        radius: float,
        dt: float,
        obstacles: ObstacleSet,
        path: GuidancePath,
        positions: np.ndarray,
        headings: np.ndarray,
    ) -> None:
        n = library.num_robots
        self.library, self.goal_radius, self.radius, self.dt = library, goal_radius, radius, dt
        self.obstacles, self.path = obstacles, path
        self.nominal_slots = library[start_formation].slots
        self._nominal = np.ascontiguousarray(self.nominal_slots, dtype=np.float64)
        self._widths = np.array([f.width for f in library.formations], np.float64)
        self.shapes = ShapeObserver(library, start_formation)
        self.metrics = EpisodeMetrics()
        self.steps = 0
        self.returns = np.zeros(n)
        self.events_obstacle = np.zeros(n, np.int64)
        self.events_robot = np.zeros(n, np.int64)
        self.action_clipped = np.zeros(n, np.int64)
        self.path_length = np.zeros(n)
        self.min_clear_obstacle = np.inf
        self.min_clear_robot = np.inf
        self.shape_error_sum = 0.0
        self.effort = np.zeros(4)  # integral of v^2 + w^2, integral of |w|, sum dv^2, sum dw^2
        self._last_cmd = np.zeros((n, 2))  # the previous step's commands (v, w)
        self.arrival = np.full(n, np.nan)
        # steps with the closest pair below d_safe, the closest pair, the same after SETTLE_S
        self._pairs = np.array([0.0, np.inf, np.inf])
        self.oracle_formations: list[str] = []
        self._oracle_warm = (np.zeros(n), np.full(n, -1, np.int64))  # the oracle assignment's last potentials and columns
        self.trajectory: list[np.ndarray] = [np.column_stack([positions, headings])]

    # ------------------------------------------------------------------------------ feeding
    def clearances(self, obstacle: np.ndarray, robot: np.ndarray) -> None:
        """This step's gaps (m) to obstacles and teammates (the reset's observation included)."""
        lo_o, lo_r = _least_two(obstacle, robot)
        self.min_clear_obstacle = min(self.min_clear_obstacle, lo_o)
        self.min_clear_robot = min(self.min_clear_robot, lo_r)

    def record(
        self,
        v: np.ndarray,
        w: np.ndarray,
        p: np.ndarray,
        h: np.ndarray,
        moved: np.ndarray,
        events: tuple[np.ndarray, np.ndarray],
        clipped: np.ndarray,
        facts: dict,
        own: np.ndarray | None,
    ) -> None:
        """One control step: commands (m/s, rad/s), new positions and headings, displacements
        ``(N, 2)``, collision events (obstacle, robot) per robot, clipped action components, the
        env's facts and the policy's own target (or None)."""
        self.steps += 1
        self.shape_error_sum += facts["formation_error"]
        # the arithmetic in one compiled call, the counters (clipped actions, events) included
        self.trajectory.append(_record_kernel(
            v, w, p, h, moved, facts["goal_dist"], facts["robot_clearance"], self.steps, self.dt, self.radius, self.goal_radius,
            self.path_length, self.effort, self._last_cmd, self.steps > 1, self.arrival, self._pairs,
            clipped, events[0], events[1], self.action_clipped, self.events_obstacle, self.events_robot,
        ))
        t = self.steps * self.dt
        if not self.metrics.due(t):
            return
        # the mean heading, the nominal target (the starting slots turned to it) and the
        # oracle's path geometry in one compiled call
        _, nominal, c, a, b, q = _sample_targets(np.ascontiguousarray(h, dtype=np.float64), self._nominal, p, self.path.table, self.path.s)
        own = own if own is not None and len(own) == len(p) else None
        self.metrics.record(t, p, own, nominal, self._oracle_at(p, c, a, b, q))

    def oracle_target(self, p: np.ndarray) -> np.ndarray:
        """Target positions ``(N, 2)`` in robot order of the oracle formation at the team's position."""
        return self._oracle_at(p, *_oracle_path(p, self.path.table, self.path.s))

    def _oracle_at(self, p: np.ndarray, c: np.ndarray, a: np.ndarray, b: np.ndarray, q: np.ndarray) -> np.ndarray:
        """:meth:`oracle_target` given :func:`~deform_env.kernels.oracle_path`'s points."""
        tangent = float(np.arctan2(*(b - a)[::-1])) if np.hypot(*(b - a)) > 1e-9 else 0.0  # numpy's arctan2, as before
        lib = self.library
        k, cent, cost = _oracle_fit(p, c, q, tangent, self.obstacles.segments, self.obstacles.discs, self._widths, 2 * self.radius + 0.04, lib.slot_array)
        name = lib.formations[k].name
        if not self.oracle_formations or self.oracle_formations[-1] != name:
            self.oracle_formations.append(name)
        # the optimal labelling: the warm-started solver's where it is the only optimum by a
        # margin (which SciPy's solver then returns too), else SciPy's choice among the tied
        unique, cols = _unique_assignment(cost, *self._oracle_warm)
        if not unique:
            _, cols = linear_sum_assignment(cost)
        return cent[cols]

    # ------------------------------------------------------------------------------ reading
    @property
    def below_safe(self) -> int:
        """Steps so far with some pair of robots closer than d_safe (centre to centre)."""
        return int(self._pairs[0])

    @property
    def min_pair(self) -> float:
        """The closest two robots came so far, centre to centre, m (inf before the first step)."""
        return float(self._pairs[1])

    @property
    def min_pair_settled(self) -> float:
        """The same after the first ``SETTLE_S`` seconds, m."""
        return float(self._pairs[2])

    def collision_count(self, i: int) -> int:
        """Robot i's collision events so far (obstacle + teammate)."""
        return int(self.events_obstacle[i] + self.events_robot[i])

    def summary(self, scenario: str, reached: bool, truncated: bool) -> dict:
        """``infos[agent]["episode"]`` (see the module docstring)."""
        obstacle = int(self.events_obstacle.sum())
        robot = int(self.events_robot.sum() // 2)
        mean_path = float(self.path_length.mean())
        n = max(1, self.steps - 1)
        return {
            "scenario": scenario,
            "num_robots": self.library.num_robots,
            "success": bool(reached and obstacle + robot == 0 and not truncated),
            "reached_goal": bool(reached),
            "truncated": bool(truncated),
            "steps": int(self.steps),
            "time": round(self.steps * self.dt, 6),
            "collisions": obstacle + robot,
            "robot_obstacle_collisions": obstacle,
            "robot_robot_collisions": robot,
            "min_obstacle_clearance": self.min_clear_obstacle,
            "min_robot_clearance": self.min_clear_robot,
            "mean_path_length": mean_path,
            "guidance_path_length": self.path.length,
            "action_clipped": int(self.action_clipped.sum()),
            "mean_shape_error": self.shape_error_sum / max(1, self.steps),
            "formation_switches": max(0, len(self.shapes.sequence) - 1),
            "path_length_ratio": float(mean_path / max(self.path.length, 1e-9)),
            "makespan": float(np.nanmax(self.arrival)) if reached else None,
            "flowtime": float(np.nansum(self.arrival)) if reached else None,
            "control_effort": float(self.effort[0]),
            "total_turning": float(self.effort[1]),
            "rms_dv": float(np.sqrt(self.effort[2] / n)),
            "rms_dw": float(np.sqrt(self.effort[3] / n)),
            "time_below_d_safe": self.below_safe * self.dt,
            "min_pair_distance": self.min_pair,
            "min_pair_distance_settled": self.min_pair_settled,
            "oracle_formations": list(self.oracle_formations),
            **self.metrics.summary(),
            "formations": list(self.shapes.sequence),
        }
