"""Park-style baseline: a PSO formation controller with DEFORM's width check bolted on
(registry key ``park``).

What the DEFORM paper compares against as "Park's [9]" is a distributed PSO-based formation
controller with formation reconfiguration, to which the DEFORM authors added their own
FindMaxFeasibleWidth and potential-field avoidance (the paper's Section VII; our reading of the
comparison is in ``docs/baselines.md``).  We rebuild it by composition, reusing the expert's
pipeline with one stage replaced:

* shape selection, width check (Algorithm 1) and the avoidance mode (Eq. 2) are
  :class:`deform_policies.deform.DeformPolicy`'s own: this class is the expert with its
  controller stage replaced by :class:`PSOController` (a public constructor argument);
* **no task assignment**: slot labels stay fixed (robot i holds slot i of every formation, robot
  0 leads) — ``AssignmentConfig(enabled=False)``;
* the reference is the consensus of Eq. 6 (the paper's Eq. 9 structure with the local goal as
  one more vote), computed by :func:`policies.deform.consensus.consensus_reference`;
* the MPC is replaced by a **particle swarm** per robot (:func:`pso_command`): a particle is
  one command ``(v, w)`` held for ``horizon`` steps (the "reduced search space"), searched inside
  the dynamic window around the previous command intersected with the input bounds; the
  fitness rolls the unicycle out and adds reference tracking, heading, inter-robot and
  obstacle penalties and a command-change cost (see ``docs/baselines.md``).

PSO parameters: Park publishes none, so the standard constriction-equivalent values are used
(swarm 30, 30 iterations, inertia 0.7298, c1 = c2 = 1.49618, particle-velocity clamp 20 % of the
box), seeded per episode and robot.  Tuning (ours, on ``open``/``corridor`` seeds 0-2): a 1.5 s
horizon (15 steps) and a dynamic window of 0.5 m/s^2 and 3 rad/s^2 — narrower windows made
the robots overshoot their slots; the penalty weights below keep the swarm's best particle
collision-free in the corridor.  The swarm is seeded with the previous best command and with
Eq. 7's reference input, clipped into the box.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from deform_env.geometry import wrap_angle
from deform_env.spec import TeamSpec
from deform_policies.common import TeamView
from deform_policies.deform import DeformConfig, DeformPolicy

__all__ = ["PSOConfig", "pso_fitness", "pso_bounds", "pso_command", "PSOController", "ParkPolicy"]


@dataclass(frozen=True)
class PSOConfig:
    """The PSO controller.

    Attributes:
        particles: swarm size.
        iterations: PSO iterations per control step.
        inertia: inertia weight (constriction-equivalent 0.7298).
        c1: cognitive coefficient.
        c2: social coefficient.
        clamp: particle-velocity clamp as a fraction of the box width.
        horizon: steps the command is held in the rollout.
        dt: rollout step, s.
        a_max: linear acceleration of the dynamic window, m/s^2.
        alpha_max: angular acceleration of the dynamic window, rad/s^2.
        v_max: m/s; w_max: rad/s (input bounds).
        w_heading: weight of the heading-to-reference error.
        w_collide: weight of the inter-robot penalty (d_safe, m).
        w_obstacle: weight of the obstacle penalty (d_obstacle, m).
        w_change: weight of the command change.
        d_safe: inter-robot distance below which the penalty acts, m.
        d_obstacle: obstacle distance below which the penalty acts, m.
    """

    particles: int = 30
    iterations: int = 30
    inertia: float = 0.7298
    c1: float = 1.49618
    c2: float = 1.49618
    clamp: float = 0.2
    horizon: int = 15
    dt: float = 0.1
    a_max: float = 0.5
    alpha_max: float = 3.0
    v_max: float = 0.22
    w_max: float = 1.5
    w_heading: float = 0.05
    w_collide: float = 200.0
    w_obstacle: float = 200.0
    w_change: float = 0.1
    d_safe: float = 0.3
    d_obstacle: float = 0.2


def pso_fitness(
    u: np.ndarray, state: np.ndarray, ref: np.ndarray, u_prev: np.ndarray, neighbours: np.ndarray, obstacles: np.ndarray, cfg: PSOConfig
) -> np.ndarray:
    """The PSO fitness of ``u (P, 2)`` candidate commands held over the horizon.

    Args:
        state: ``(3,)`` x, y, heading.
        ref: ``(2,)`` the reference position (Eq. 6), m.
        u_prev: ``(2,)`` the previous command.
        neighbours: ``(K, 4)`` teammates' x, y, vx, vy (constant-velocity prediction).
        obstacles: ``(M, 2)`` known obstacle points near the robot.

    Returns:
        ``(P,)`` costs.
    """
    p_n = len(u)
    k = np.arange(1, cfg.horizon + 1)
    th = state[2] + np.outer(u[:, 1], k) * cfg.dt  # heading after step k (P, H)
    th_prev = np.concatenate([np.full((p_n, 1), state[2]), th[:, :-1]], axis=1)
    x = state[0] + np.cumsum(u[:, :1] * np.cos(th_prev) * cfg.dt, axis=1)
    y = state[1] + np.cumsum(u[:, :1] * np.sin(th_prev) * cfg.dt, axis=1)
    ex, ey = x - ref[0], y - ref[1]
    cost = (ex**2 + ey**2).sum(axis=1)
    dist = np.hypot(ex, ey)
    bearing = np.arctan2(-ey, -ex)
    cost += cfg.w_heading * (np.minimum(dist, 1.0) * wrap_angle(th - bearing) ** 2).sum(axis=1)
    if len(neighbours):
        nx = neighbours[:, 0, None] + neighbours[:, 2, None] * k * cfg.dt  # (K, H)
        ny = neighbours[:, 1, None] + neighbours[:, 3, None] * k * cfg.dt
        d = np.hypot(x[:, None] - nx[None], y[:, None] - ny[None])  # (P, K, H)
        cost += cfg.w_collide * (np.maximum(0.0, cfg.d_safe - d) ** 2).sum(axis=(1, 2))
    if len(obstacles):
        d = np.hypot(x[..., None] - obstacles[:, 0], y[..., None] - obstacles[:, 1]).min(axis=-1)  # (P, H)
        cost += cfg.w_obstacle * (np.maximum(0.0, cfg.d_obstacle - d) ** 2).sum(axis=1)
    cost += cfg.w_change * ((u - u_prev) ** 2).sum(axis=1)
    return cost


def pso_bounds(u_prev: np.ndarray, cfg: PSOConfig) -> tuple[np.ndarray, np.ndarray]:
    """The search box: the dynamic window around ``u_prev`` intersected with the input bounds."""
    lo = np.array([max(0.0, u_prev[0] - cfg.a_max * cfg.dt), max(-cfg.w_max, u_prev[1] - cfg.alpha_max * cfg.dt)])
    hi = np.array([min(cfg.v_max, u_prev[0] + cfg.a_max * cfg.dt), min(cfg.w_max, u_prev[1] + cfg.alpha_max * cfg.dt)])
    return lo, np.maximum(hi, lo)


def pso_command(
    state: np.ndarray,
    ref: np.ndarray,
    u_prev: np.ndarray,
    u_hint: np.ndarray,
    neighbours: np.ndarray,
    obstacles: np.ndarray,
    cfg: PSOConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """One PSO search: the best command ``(v, w)`` inside the box, and its fitness.

    ``u_prev`` is the previous command (the box centre and one seed particle), ``u_hint`` a
    second seed (Eq. 7's reference input); the other particles start uniformly in the box.
    Every particle stays inside the box (positions are clipped after each move).
    """
    lo, hi = pso_bounds(np.asarray(u_prev, float), cfg)
    width = hi - lo
    x = lo + rng.random((cfg.particles, 2)) * width
    x[0] = np.clip(u_prev, lo, hi)
    x[1] = np.clip(u_hint, lo, hi)
    vel = (rng.random((cfg.particles, 2)) - 0.5) * cfg.clamp * width
    f = pso_fitness(x, state, ref, u_prev, neighbours, obstacles, cfg)
    pbest, pbest_f = x.copy(), f.copy()
    g = int(np.argmin(f))
    gbest, gbest_f = x[g].copy(), float(f[g])
    vmax = cfg.clamp * width
    for _ in range(cfg.iterations):
        r1, r2 = rng.random((cfg.particles, 2)), rng.random((cfg.particles, 2))
        vel = cfg.inertia * vel + cfg.c1 * r1 * (pbest - x) + cfg.c2 * r2 * (gbest - x)
        vel = np.clip(vel, -vmax, vmax)
        x = np.clip(x + vel, lo, hi)
        f = pso_fitness(x, state, ref, u_prev, neighbours, obstacles, cfg)
        better = f < pbest_f
        pbest[better], pbest_f[better] = x[better], f[better]
        g = int(np.argmin(pbest_f))
        if pbest_f[g] < gbest_f:
            gbest, gbest_f = pbest[g].copy(), float(pbest_f[g])
    return gbest, gbest_f


class PSOController:
    """The expert's controller stage replaced by one PSO search per robot and step
    (:func:`pso_command`), seeded per episode and robot.

    Args:
        pso: the PSO parameters.

    Attributes:
        diagnostics: ``pso_solves``, the searches run.
    """

    def __init__(self, pso: PSOConfig = PSOConfig()) -> None:
        self.pso = pso
        self.diagnostics = {"pso_solves": 0}

    def reset(self, spec: TeamSpec, seed: int | None = None) -> None:
        seed = 0 if seed is None else int(seed)
        self._rngs = [np.random.default_rng([seed, i, 0x5A]) for i in range(spec.num_robots)]
        self.diagnostics = {"pso_solves": 0}

    def command(self, i: int, view: TeamView, state: np.ndarray, target: np.ndarray, v_r: float, w_r: float, obstacle_pts: np.ndarray) -> tuple[float, float]:
        """Robot i's command ``(v, w)`` towards ``target`` (m); ``(v_r, w_r)`` seeds the swarm."""
        cfg = self.pso
        travel = cfg.v_max * cfg.horizon * cfg.dt  # how far a robot can go within the horizon, m
        d = np.linalg.norm(view.pos - view.pos[i], axis=1)
        sel = [j for j in range(len(d)) if j != i and d[j] <= 2 * travel + cfg.d_safe]  # both may move
        vj = view.vel[sel, 0]
        nbrs = np.column_stack([view.pos[sel], vj * np.cos(view.heading[sel]), vj * np.sin(view.heading[sel])]) if sel else np.zeros((0, 4))
        obs = obstacle_pts
        if len(obs):
            obs = obs[np.linalg.norm(obs - view.pos[i], axis=1) <= travel + cfg.d_obstacle]
        # the window is centred on the measured (v, w), clipped into the bounds
        u_prev = np.clip(view.vel[i], [0.0, -cfg.w_max], [cfg.v_max, cfg.w_max])
        u, _ = pso_command(state, np.asarray(target, float), u_prev, np.array([v_r, w_r]), nbrs, obs, cfg, self._rngs[i])
        self.diagnostics["pso_solves"] += 1
        return float(u[0]), float(u[1])


class ParkPolicy(DeformPolicy):
    """Park-style: DEFORM's width check, shape selection and avoidance, fixed slots, PSO control.

    The expert with its controller stage replaced by :class:`PSOController` and task assignment
    switched off; nothing of the expert is overridden.

    Args:
        pso: the PSO controller's parameters.
        config: the DEFORM stages reused (default: Table I with assignment switched off).
        target_formation: form and hold this formation (Table II mode).
    """

    def __init__(self, pso: PSOConfig = PSOConfig(), config: DeformConfig | None = None, target_formation: str | None = None) -> None:
        base = config if config is not None else DeformConfig()
        base = replace(base, profile="park", assignment=replace(base.assignment, enabled=False))
        super().__init__(base, target_formation, controller=PSOController(pso))
        self.pso = pso
