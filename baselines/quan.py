"""Quan-style baseline: per-robot trajectory optimisation with the graph-Laplacian formation
similarity cost (registry key ``quan``).

After Quan et al. (ICRA 2022, the code DEFORM's "Quan's [5]" rests on; our reading in
``docs/baselines.md``), in 2-D for unicycles:

* every robot plans its own short trajectory — ``waypoints`` points ``q_1..q_K`` spaced
  ``spacing_s`` apart after its current position ``q_0`` — by minimising, with L-BFGS
  (``scipy.optimize.minimize(method="L-BFGS-B")``, at most ``max_iter`` iterations, Quan's
  20 with the formation term on), the cost of :func:`trajectory_cost`:
  smoothness (squared accelerations), progress (squared distance of ``q_K`` to the robot's
  local goal, the analogue of Quan's time cost), cubic obstacle, swarm and dynamic-feasibility
  penalties, and the **formation similarity** ``|L^(P) - L^(P*)|_F^2`` of the normalised
  graph Laplacian with squared-distance weights (:func:`similarity_cost`) at each sample,
  with the other robots at their broadcast plans' positions at the same time;
* as in Quan's code the formation term's gradient is **normalised to unit length** per
  sample (``normalized_gradient``; the exact gradient is an ablation switch);
* the formation target is the **nominal** starting formation, invariant to rotation, scale
  and translation; there is **no switching** and no task assignment;
* plans are shared (the team broadcast): each robot uses its teammates' latest plans,
  extrapolated at constant end velocity; every robot re-plans every ``replan_s``;
* a unicycle tracker follows the plan's point ``track_ahead_s`` ahead (pure pursuit).

The local goal of robot i is its slot of the nominal formation placed at the team's mean
look-ahead point, oriented along the path; the robot's obstacle knowledge is its lidar plus
the team's depth-camera memory (as the expert's, :func:`deform_policies.common.local_obstacles`).

Tuning (ours, on ``open`` and ``corridor`` seeds 0-2): Quan's weights are for drones at
1.5 m/s; the feasibility penalties here are written on the dimensionless ``|v|^2 / v_max^2 - 1``
so that they act at 0.2 m/s, and their weight is raised to 1e5 (DEFORM's "significantly
increased the weight of dynamic feasibility"); obstacle and swarm weights keep Quan's 5e4 with
clearances of the robot radius + 0.12 m and 0.3 m; the formation weight 10 (with the unit
gradient, the formation pull per sample is 10 x the sample time) is the largest that did not
stop the team in the corridor's neck.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from deform_env.metrics import normalized_laplacian
from deform_env.policy import Policy
from deform_env.spec import TeamSpec
from deform_policies.common import ObstacleMemory, TeamView, VirtualStructure, heading_error, local_obstacles, turn_rate

__all__ = ["QuanConfig", "similarity_cost", "similarity_gradient", "similarity_batch", "trajectory_cost", "QuanPolicy"]


@dataclass(frozen=True)
class QuanConfig:
    """Parameters of the Quan-style planner (see the module docstring for the tuning).

    Attributes:
        waypoints: planned points K after the current position.
        spacing_s: time between waypoints, s.
        replan_s: re-plan period, s.
        max_iter: L-BFGS iterations per plan.
        w_smooth: weight of the squared accelerations.
        w_goal: weight of the squared distance of the last point to the local goal.
        w_obstacle: weight of the cubic obstacle penalty (clearance ``c_obstacle``, m).
        w_swarm: weight of the cubic swarm penalty (centre distance ``c_swarm``, m).
        w_feasibility: weight of the cubic speed and acceleration penalties.
        w_formation: weight of the formation similarity term.
        c_obstacle: m; c_swarm: m.
        v_max: m/s; a_max: m/s^2.
        formation_until: the formation, obstacle and swarm terms act on samples before this
            fraction of the horizon (Quan: 2/3).
        normalized_gradient: Quan's unit-length formation gradient (False: the exact one).
        track_ahead_s: the tracker aims at the plan this far ahead, s.
        k_turn: tracker turn gain, (rad/s) per rad.
    """

    waypoints: int = 6
    spacing_s: float = 0.5
    replan_s: float = 0.5
    max_iter: int = 20
    w_smooth: float = 1.0
    w_goal: float = 10.0
    w_obstacle: float = 5e4
    w_swarm: float = 5e4
    w_feasibility: float = 1e5
    w_formation: float = 10.0
    c_obstacle: float = 0.225
    c_swarm: float = 0.3
    v_max: float = 0.22
    a_max: float = 0.5
    formation_until: float = 2.0 / 3.0
    normalized_gradient: bool = True
    track_ahead_s: float = 0.5
    k_turn: float = 2.0


# ---------------------------------------------------------------------------------- the metric
def similarity_cost(points: np.ndarray, desired: np.ndarray) -> float:
    """Quan's formation similarity ``f = |L^(P) - L^(P*)|_F^2`` (squared-distance weights, complete
    graph, rows in robot order; the paper's Eqs. 11-13).  ``points``, ``desired``: ``(N, 2)``."""
    return float(((normalized_laplacian(points) - normalized_laplacian(desired)) ** 2).sum())


def _laplacian_batch(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For ``p (S, N, 2)``: pairwise differences, squared-distance weights, inverse square-root
    degrees and the normalised Laplacians ``(S, N, N)``."""
    diff = p[:, :, None, :] - p[:, None, :, :]
    w = (diff**2).sum(-1)
    s = 1.0 / np.sqrt(w.sum(axis=2))
    lap = np.eye(p.shape[1]) - s[:, :, None] * w * s[:, None, :]
    return diff, w, s, lap


def similarity_batch(points: np.ndarray, desired_laplacian: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`similarity_cost` and :func:`similarity_gradient` for ``points (S, N, 2)`` against one
    desired Laplacian ``(N, N)``: returns ``f (S,)`` and ``df/dp (S, N, 2)``."""
    diff, w, s, lap = _laplacian_batch(np.asarray(points, float))
    delta = lap - desired_laplacian
    idx = np.arange(lap.shape[1])
    delta[:, idx, idx] = 0.0
    f = (delta**2).sum(axis=(1, 2))
    row = s**3 * ((w * delta) * s[:, None, :]).sum(axis=2)  # d_i^-1.5 sum_k w_ik Delta_ik / sqrt(d_k)
    dw = -4.0 * delta * s[:, :, None] * s[:, None, :] + 2.0 * (row[:, :, None] + row[:, None, :])
    dw[:, idx, idx] = 0.0
    return f, 2.0 * (dw[..., None] * diff).sum(axis=2)


def similarity_gradient(points: np.ndarray, desired: np.ndarray) -> np.ndarray:
    """``df/dp (N, 2)`` of :func:`similarity_cost` (with the factor 2 that Quan's released code
    drops).

    With ``Delta = L^ - L^*``, degrees ``d`` and weights ``w_ij = |p_i - p_j|^2``::

        df/dw_ij = -4 Delta_ij / sqrt(d_i d_j) + 2 / d_i^1.5 sum_k w_ik Delta_ik / sqrt(d_k)
                                               + 2 / d_j^1.5 sum_k w_jk Delta_jk / sqrt(d_k)
        df/dp_i  = sum_j df/dw_ij * 2 (p_i - p_j)
    """
    return similarity_batch(np.asarray(points, float)[None], normalized_laplacian(desired))[1][0]


# ---------------------------------------------------------------------------------- the plan
def trajectory_cost(
    z: np.ndarray,
    q0: np.ndarray,
    v0: np.ndarray,
    goal: np.ndarray,
    others: np.ndarray,
    desired_laplacian: np.ndarray,
    index: int,
    obstacles: np.ndarray,
    cfg: QuanConfig,
) -> tuple[float, np.ndarray]:
    """Robot ``index``'s plan cost and its gradient (the formation part possibly normalised).

    Args:
        z: ``(2K,)`` the waypoints q_1..q_K, flattened, m.
        q0: ``(2,)`` current position; v0: ``(2,)`` current velocity vector, m/s.
        goal: ``(2,)`` local goal, m.
        others: ``(K, N, 2)`` every robot's predicted position at each waypoint time (this
            robot's row is replaced by its own waypoint).
        desired_laplacian: ``(N, N)`` the nominal formation's normalised Laplacian.
        obstacles: ``(M, 2)`` known obstacle points.

    Returns:
        ``(J, dJ/dz)``.
    """
    k_n, tau = cfg.waypoints, cfg.spacing_s
    q = z.reshape(k_n, 2)
    g = np.zeros_like(q)
    qa = np.vstack([q0, q])
    vel = np.diff(qa, axis=0) / tau  # v_1..v_K
    va = np.vstack([v0, vel])
    acc = np.diff(va, axis=0) / tau  # a_1..a_K
    # smoothness: w sum |a_k|^2 tau
    j = cfg.w_smooth * tau * float((acc**2).sum())
    ga = 2.0 * cfg.w_smooth * tau * acc  # dJ/da_k
    # feasibility: w tau max(0, |v|^2/v_max^2 - 1)^3 and likewise for a
    rv = np.maximum(0.0, (vel**2).sum(1) / cfg.v_max**2 - 1.0)
    j += cfg.w_feasibility * tau * float((rv**3).sum())
    gv = (cfg.w_feasibility * tau * 3.0 * rv**2 * 2.0 / cfg.v_max**2)[:, None] * vel
    ra = np.maximum(0.0, (acc**2).sum(1) / cfg.a_max**2 - 1.0)
    j += cfg.w_feasibility * tau * float((ra**3).sum())
    ga += (cfg.w_feasibility * tau * 3.0 * ra**2 * 2.0 / cfg.a_max**2)[:, None] * acc
    # chain a_k = (v_k - v_{k-1}) / tau; v_k = (q_k - q_{k-1}) / tau
    gv += ga / tau
    gv[:-1] -= ga[1:] / tau
    g += gv / tau
    g[:-1] -= gv[1:] / tau
    # progress
    e = q[-1] - goal
    j += cfg.w_goal * float(e @ e)
    g[-1] += 2.0 * cfg.w_goal * e
    active = np.flatnonzero(np.arange(1, k_n + 1) <= cfg.formation_until * k_n + 1e-9)
    qs = q[active]  # (S, 2)
    if len(obstacles):
        dvec = qs[:, None, :] - obstacles[None]  # (S, M, 2)
        dist = np.sqrt((dvec**2).sum(-1))
        viol = np.maximum(0.0, cfg.c_obstacle - dist)
        if viol.any():
            j += cfg.w_obstacle * tau * float((viol**3).sum())
            g[active] -= cfg.w_obstacle * tau * ((3.0 * viol**2 / np.maximum(dist, 1e-9))[..., None] * dvec).sum(axis=1)
    pts = others[active].copy()  # (S, N, 2)
    pts[:, index] = qs
    if pts.shape[1] > 1:
        dvec = qs[:, None, :] - np.delete(pts, index, axis=1)
        sv = np.maximum(0.0, cfg.c_swarm**2 - (dvec**2).sum(-1))  # (S, N-1)
        if sv.any():
            j += cfg.w_swarm * tau * float((sv**3).sum())
            g[active] -= cfg.w_swarm * tau * ((6.0 * sv**2)[..., None] * dvec).sum(axis=1)
        f, gf = similarity_batch(pts, desired_laplacian)
        gf = gf[:, index]
        j += cfg.w_formation * tau * float(f.sum())
        if cfg.normalized_gradient:
            nrm = np.hypot(gf[:, 0], gf[:, 1])
            gf = np.where(nrm[:, None] > 1e-7, gf / np.maximum(nrm, 1e-7)[:, None], 0.0)
        g[active] += cfg.w_formation * tau * gf
    return j, g.ravel()


class QuanPolicy(Policy):
    """The Quan-style team policy (see the module docstring).

    Args:
        config: planner parameters.
        target_formation: form and hold this formation around the starting centroid instead of
            navigating (the convergence experiments of Table II).
    """

    def __init__(self, config: QuanConfig = QuanConfig(), target_formation: str | None = None) -> None:
        self.config = config
        self.target_formation = target_formation
        self.spec: TeamSpec | None = None

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        self.spec = spec
        n = spec.num_robots
        self.memory = ObstacleMemory()
        self.structure = VirtualStructure(spec, self.target_formation or spec.start_formation, hold=self.target_formation is not None)
        self.nominal_laplacian = normalized_laplacian(self.structure.nominal)  # rotation/scale free
        self.plans: list[np.ndarray | None] = [None] * n  # (K + 1, 2) incl. the start point
        self.plan_t = np.zeros(n)
        self.t = 0.0
        self._target: dict | None = None
        self.diagnostics = {"plans": 0, "plan_iterations": 0}

    def _predict(self, j: int, times: np.ndarray, view: TeamView) -> np.ndarray:
        """Robot j's position at absolute ``times`` from its latest plan (constant end velocity)."""
        plan = self.plans[j]
        if plan is None:
            v = view.vel[j, 0] * np.array([np.cos(view.heading[j]), np.sin(view.heading[j])])
            return view.pos[j] + (times - self.t)[:, None] * v
        tau = self.config.spacing_s
        tk = self.plan_t[j] + tau * np.arange(len(plan))
        out = np.column_stack([np.interp(times, tk, plan[:, 0]), np.interp(times, tk, plan[:, 1])])
        late = times > tk[-1]
        if late.any():
            v_end = (plan[-1] - plan[-2]) / tau
            out[late] = plan[-1] + (times[late] - tk[-1])[:, None] * v_end
        return out

    def _plan(self, i: int, view: TeamView, goal: np.ndarray, obstacles: np.ndarray) -> None:
        c = self.config
        k_n, tau = c.waypoints, c.spacing_s
        n = len(view.agents)
        times = self.t + tau * np.arange(1, k_n + 1)
        others = np.stack([self._predict(j, times, view) for j in range(n)], axis=1)  # (K, N, 2)
        q0 = view.pos[i]
        v0 = view.vel[i, 0] * np.array([np.cos(view.heading[i]), np.sin(view.heading[i])])
        if self.plans[i] is not None:
            z0 = self._predict(i, times, view)
        else:
            z0 = q0 + np.outer(np.arange(1, k_n + 1) / k_n, goal - q0) * min(1.0, c.v_max * k_n * tau / max(np.hypot(*(goal - q0)), 1e-9))
        res = minimize(trajectory_cost, z0.ravel(), args=(q0, v0, goal, others, self.nominal_laplacian, i, obstacles, c), jac=True, method="L-BFGS-B",
                       options={"maxiter": c.max_iter, "maxfun": 2 * c.max_iter})
        self.plans[i] = np.vstack([q0, res.x.reshape(k_n, 2)])
        self.plan_t[i] = self.t
        self.diagnostics["plans"] += 1
        self.diagnostics["plan_iterations"] += int(res.nit)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        spec, c = self.spec, self.config
        if spec is None:
            raise RuntimeError("QuanPolicy.act() before reset(spec)")
        view = TeamView.decode(spec, observations)
        self.memory.observe(spec, view, self.t)
        horizon = c.v_max * c.waypoints * c.spacing_s + c.c_obstacle + 0.5
        _, pts = local_obstacles(spec, view, self.memory, horizon)
        goals = self.structure.slots(view)
        out = {}
        for i, agent in enumerate(view.agents):
            plan = self.plans[i]
            stale = plan is None or self.t - self.plan_t[i] >= c.replan_s - 1e-9
            if not stale and np.linalg.norm(self._predict(i, np.array([self.t]), view)[0] - view.pos[i]) > 0.3:
                stale = True  # deviated from the plan
            if stale:
                self._plan(i, view, goals[i], pts[i])
            aim = self._predict(i, np.array([self.t + c.track_ahead_s]), view)[0] - view.pos[i]
            dist = float(np.hypot(*aim))
            err = heading_error(aim, view.heading[i])
            v = min(spec.v_max, dist / c.track_ahead_s) * max(0.0, np.cos(err)) if dist > 0.02 else 0.0
            w = turn_rate(err, c.k_turn, spec.w_max) if dist > 0.02 else 0.0
            out[agent] = spec.action_from_command(v, w)
        self.t += spec.dt
        self._target = self.structure.target(goals)
        return out

    def intended_formation(self) -> dict | None:
        """The nominal formation at the team's local goal (Quan's metric is scale-free: the
        robots may hold a scaled copy, which e_sim does not penalise)."""
        return self._target

    def formation_history(self) -> list[str]:
        return [] if self.spec is None else [self.structure.shape]
