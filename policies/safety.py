"""A safety layer for any team policy: ``SafetyFilter(policy)`` (registry: ``safe:<key>``).

Each control step the filter takes the wrapped policy's actions and, robot by robot, changes
as little as it can so that on the next step

* **teammates** keep d_safe, reciprocally: robot i stays on its own side of the separating
  half-plane between it and each teammate j, ``a_ij . p_i' >= b_ij``, with ``a_ij`` the unit
  vector from j to i and the boundary ``min(d_safe + 2 margin, d_ij) / 2`` from the pair's
  midpoint on i's side (the same half-plane as the expert's hard rows of Eq. 8f,
  :func:`deform_policies.deform.mpc.separating_half_plane`).  When both robots of a pair are
  filtered, whatever their policies ask, they end the step at least ``min(d_safe, d_ij)``
  apart: d_safe holds once reached, and a pair already inside it never closes in;
* **obstacles** keep a margin: for every return of the robot's own lidar and depth camera
  (minus the returns on teammates), ``p_i'`` stays on the robot's side of the line
  ``obstacle_margin + R`` from the hit point, normal to the hit's bearing; a robot already
  nearer than that may not get nearer.

``p_i' = p_i + v dt (cos(theta + w dt / 2), sin(theta + w dt / 2))`` is the robot's position
after one control step of ``(v, w)``.  With the turn rate ``w`` held, every constraint is linear
in the speed ``v`` and ``v = 0`` satisfies all of them, so the filter's speed is the exact answer
of the per-robot problem ``min (v - v_des)^2`` subject to them: ``v = min(v_des, bounds)``.
The turn rate is kept, except that a robot whose speed a constraint ahead cut to (almost) zero
turns away from the nearest such constraint (``turn_when_blocked``), so two robots facing each
other do not wait for ever.  Where no constraint binds, the action passes unchanged, bit for bit.

The filter reads only what every policy may: each robot's observation (its pose, the team
broadcast of teammates' poses, its rays).  ``diagnostics`` counts ``filtered`` (robot-steps
whose action it changed) and ``blocked`` (of those, speed cut to zero).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from deform_env.geometry import wrap_angle
from deform_env.policy import Policy
from deform_env.spec import TeamSpec

from .common import TeamView, ray_points

__all__ = ["SafetyConfig", "SafetyFilter", "safe_policy"]


@dataclass(frozen=True)
class SafetyConfig:
    """The filter's parameters.

    Attributes:
        d_safe: inter-robot distance to keep, centre to centre, m (Table I: 0.3).
        margin: the half-planes aim for ``d_safe + 2 margin``, m, for the difference between
            the one-step model and the simulated motion.
        obstacle_margin: surface-to-obstacle distance to keep, m.
        reach: constraints from teammates and ray returns farther than this are not formed, m
            (a robot moves at most ``v_max dt`` = 0.022 m per step).
        turn_when_blocked: a robot stopped by a constraint ahead turns away from it.
        blocked_speed: below this fraction of the asked speed a robot counts as blocked.
    """

    d_safe: float = 0.3
    margin: float = 0.01
    obstacle_margin: float = 0.03
    reach: float = 1.0
    turn_when_blocked: bool = True
    blocked_speed: float = 0.05


class SafetyFilter(Policy):
    """Wraps ``policy`` and filters its actions (see the module docstring).

    Args:
        policy: any team policy (``reset`` / ``act``), or None for a filter that only filters
            the actions handed to :meth:`filter_actions` (e.g. a learner's, inside a training
            loop that computes them itself).
        config: the filter's parameters.
    """

    def __init__(self, policy: Any | None, config: SafetyConfig | None = None) -> None:
        self.policy = policy
        self.config = config if config is not None else SafetyConfig()
        self.spec: TeamSpec | None = None
        self.diagnostics_filter = {"filtered": 0, "blocked": 0}

    def __repr__(self) -> str:
        return f"SafetyFilter({self.policy!r})"

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.spec = spec
        if self.policy is not None:
            self.policy.reset(spec, seed)
        self.diagnostics_filter = {"filtered": 0, "blocked": 0}

    @property
    def diagnostics(self) -> dict[str, int]:
        """The wrapped policy's counters (if any) and the filter's."""
        inner = getattr(self.policy, "diagnostics", None) or {}
        return {**inner, **self.diagnostics_filter}

    def intended_formation(self):
        return self.policy.intended_formation() if hasattr(self.policy, "intended_formation") else None

    def formation_history(self):
        return self.policy.formation_history() if hasattr(self.policy, "formation_history") else None

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.policy is None:
            raise RuntimeError("SafetyFilter(None) wraps no policy: call filter_actions(observations, actions)")
        return self.filter_actions(observations, self.policy.act(observations))

    def filter_actions(self, observations: dict[str, np.ndarray], actions: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The filtered ``actions`` (agent -> ``(2,)`` normalised action) for the team's
        ``observations``; an action no constraint binds is passed on unchanged."""
        spec = self.spec
        view = TeamView.decode(spec, observations)
        self._view, self._team_points, self._team_constraints = view, None, None  # obstacle_points() and constraints() of this view: for the team at once, when first asked
        out = dict(actions)
        given = [(i, agent) for i, agent in enumerate(view.agents) if agent in actions]
        if not given:
            return out
        vs, ws = spec.command_from_action(np.stack([np.asarray(actions[agent], float) for _, agent in given]))  # element-wise: each robot's own
        for k, (i, agent) in enumerate(given):
            v, w = float(vs[k]), float(ws[k])
            v_f, w_f = self.command(i, view, v, w)
            if v_f != v or w_f != w:
                out[agent] = spec.action_from_command(v_f, w_f)
                self.diagnostics_filter["filtered"] += 1
                self.diagnostics_filter["blocked"] += int(v_f <= self.config.blocked_speed * v)
        return out

    # ---------------------------------------------------------------------------------- one robot
    def constraints(self, i: int, view: TeamView) -> tuple[np.ndarray, np.ndarray]:
        """Robot i's half-planes ``(a (K, 2), s (K,))``: ``a . (p' - p_i) >= -s`` with the slack
        ``s >= 0`` its current distance inside each one (m); teammates first, then ray returns."""
        if view is getattr(self, "_view", None):
            if self._team_constraints is None:
                self._team_constraints = self.team_constraints(view)
            return self._team_constraints[i]
        c, spec = self.config, self.spec
        p = view.pos[i]
        e = p - np.delete(view.pos, i, axis=0)
        d = np.hypot(e[:, 0], e[:, 1])
        near = d < c.reach
        e, d = e[near], d[near]
        a_team = np.where(d[:, None] > 1e-9, e / np.maximum(d, 1e-9)[:, None], np.array([1.0, 0.0]))
        s_team = 0.5 * (d - np.minimum(c.d_safe + 2.0 * c.margin, d))
        pts = self.obstacle_points(i, view)
        e = p - pts
        d = np.hypot(e[:, 0], e[:, 1])
        near = d < c.reach
        e, d = e[near], d[near]
        a_obs = e / np.maximum(d, 1e-9)[:, None]
        s_obs = np.maximum(0.0, d - (spec.radius + c.obstacle_margin))
        return np.vstack([a_team, a_obs]), np.concatenate([s_team, s_obs])

    def team_constraints(self, view: TeamView) -> list[tuple[np.ndarray, np.ndarray]]:
        """Every robot's :meth:`constraints` (the same values, in the same order), computed for the
        team at once: the same element-wise operations on all robots' pairs and returns."""
        c, spec = self.config, self.spec
        n = len(view.agents)
        # teammates: e[i, j] = p_i - p_j, robot i's rows in the order of np.delete(pos, i)
        other = _others(n)
        e = view.pos[:, None, :] - view.pos[other]  # (n, n-1, 2)
        d = np.hypot(e[..., 0], e[..., 1])
        a_team = np.where(d[..., None] > 1e-9, e / np.maximum(d, 1e-9)[..., None], np.array([1.0, 0.0]))
        s_team = 0.5 * (d - np.minimum(c.d_safe + 2.0 * c.margin, d))
        near_team = d < c.reach
        # ray returns: all robots' points at once, in robot order
        pts, owner = self._returns(view)
        e = view.pos[owner] - pts
        d = np.hypot(e[:, 0], e[:, 1])
        a_obs = e / np.maximum(d, 1e-9)[:, None]
        s_obs = np.maximum(0.0, d - (spec.radius + c.obstacle_margin))
        near_obs = d < c.reach
        # robot by robot: its teammates' rows, then its returns' (a stable sort by robot keeps that order)
        robot = np.concatenate([np.repeat(np.arange(n), n - 1), owner])
        near = np.concatenate([near_team.ravel(), near_obs])
        order = np.argsort(robot[near], kind="stable")
        a = np.concatenate([a_team.reshape(-1, 2), a_obs])[near][order]
        slack = np.concatenate([s_team.ravel(), s_obs])[near][order]
        cuts = np.cumsum(np.bincount(robot[near], minlength=n))[:-1]
        return list(zip(np.split(a, cuts), np.split(slack, cuts)))

    def obstacle_points(self, i: int, view: TeamView) -> np.ndarray:
        """Robot i's own lidar and depth returns ``(K, 2)`` (m), minus those on teammates."""
        if view is getattr(self, "_view", None):
            if self._team_points is None:
                self._team_points = self.team_obstacle_points(view)
            return self._team_points[i]
        spec = self.spec
        pos, th = view.pos[i : i + 1], view.heading[i : i + 1]
        pts = [ray_points(pos, th, view.lidar[i : i + 1], spec.lidar_offsets, spec.lidar.range_max)]
        if view.depth.shape[1]:
            pts.append(ray_points(pos, th, view.depth[i : i + 1], spec.depth_offsets, spec.depth.range_max))
        pts = np.vstack(pts)
        others = np.delete(view.pos, i, axis=0)
        if len(pts) and len(others):
            d = np.min(np.hypot(*(pts[:, None] - others[None]).transpose(2, 0, 1)), axis=1)
            pts = pts[d > spec.radius + 0.05]
        return pts

    def team_obstacle_points(self, view: TeamView) -> list[np.ndarray]:
        """Every robot's :meth:`obstacle_points` within ``config.reach`` of it (the same values, in
        the same order; the farther ones form no constraint), computed for the team at once."""
        pts, owner = self._returns(view)
        counts = np.bincount(owner, minlength=len(view.agents))
        return np.split(pts, np.cumsum(counts)[:-1])

    def _returns(self, view: TeamView) -> tuple[np.ndarray, np.ndarray]:
        """All robots' returns within reach, minus those on teammates: points ``(K, 2)`` (m) in
        robot order (each robot's lidar returns, then its depth returns) and their robots ``(K,)``."""
        spec = self.spec
        n = len(view.agents)
        near = self.config.reach + 1e-6  # a return's distance from the robot is its range (the rays start at the centre)
        if not hasattr(self, "_rays") or self._rays[0] is not spec:  # both sensors' rays side by side: offsets and range_max of each
            offsets = np.concatenate([spec.lidar_offsets, spec.depth_offsets])
            rmax = np.concatenate([np.full(len(spec.lidar_offsets), spec.lidar.range_max), np.full(len(spec.depth_offsets), spec.depth.range_max)])
            self._rays = (spec, offsets, rmax)
        _, offsets, rmax = self._rays
        ranges = np.hstack([view.lidar, view.depth])
        ranges = np.where(ranges < near, ranges, rmax)
        pts = ray_points(view.pos, view.heading, ranges, offsets, rmax)
        owner = np.repeat(np.arange(n), (ranges < rmax - 1e-4).sum(axis=1))
        if len(pts) and n > 1:
            d = np.hypot(*(pts[:, None] - view.pos[None]).transpose(2, 0, 1))
            d[np.arange(len(pts)), owner] = np.inf
            keep = np.min(d, axis=1) > spec.radius + 0.05
            pts, owner = pts[keep], owner[keep]
        return pts, owner

    def command(self, i: int, view: TeamView, v: float, w: float) -> tuple[float, float]:
        """Robot i's filtered ``(v, w)`` (m/s, rad/s) for the asked ``(v, w)``."""
        spec = self.spec
        if v <= 0.0:
            return v, w
        a, s = self.constraints(i, view)
        if not len(a):
            return v, w
        th = view.heading[i] + 0.5 * w * spec.dt
        u = np.array([np.cos(th), np.sin(th)])
        rate = a @ u  # d(a . p') / d(v dt)
        closing = rate < 0.0
        if not closing.any():
            return v, w
        bound = s[closing] / (-rate[closing] * spec.dt)
        k = int(np.argmin(bound))
        v_f = float(min(v, bound[k]))
        if v_f >= v:
            return v, w
        v_f = max(0.0, v_f)
        if self.config.turn_when_blocked and v_f <= self.config.blocked_speed * v:
            away = np.arctan2(a[closing][k][1], a[closing][k][0])  # the constraint's normal points away from what blocks
            w = float(np.clip(2.0 * wrap_angle(away - view.heading[i]), -spec.w_max, spec.w_max))
        return v_f, w


@functools.lru_cache(maxsize=16)
def _others(n: int) -> np.ndarray:
    """``(n, n-1)``: row i lists the robots other than i, in index order (read-only)."""
    out = np.array([[j for j in range(n) if j != i] for i in range(n)], dtype=np.intp).reshape(n, max(n - 1, 0))
    out.setflags(write=False)
    return out


def safe_policy(key: str, **options: Any) -> SafetyFilter:
    """The registry's ``safe:KEY``: the policy ``make_policy(KEY, **options)`` behind a default
    :class:`SafetyFilter`."""
    from deform_env.registry import make_policy

    if not key:
        raise ValueError("safe:KEY needs the key of the policy to filter, e.g. safe:pretrained:corridor")
    return SafetyFilter(make_policy(key, **options))
