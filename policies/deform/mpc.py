"""The consensus MPC of Eq. 8, built once as a parametric CasADi solver.

For robot i, over the horizon m = 0..M-1 (Table I: M = 40, t_k = 0.1 s)::

    min   sum_m |x_{m+1} - x_r|_Q^2 + |u_m - u_r|_R^2 + w_eps eps^2           (8a)
    s.t.  x_{m+1} = x_m + t_k f(x_m, u_m)   (forward-Euler unicycle, Eq. 1)    (8b)
          0 <= v_m <= v_max,  |w_m| <= w_max   on every step                    (8c, 8d)
          eps_th <= eps <= 0                                                   (8e)
          |p_{m+1} - p_j| >= d_safe + eps   for the neighbours j               (8f)

Parameters (one solver serves every robot): the initial state x_0, the reference state x_r
(Eq. 6) and input u_r (Eq. 7), and ``K`` neighbours' positions and velocities.  The paper holds
the neighbours fixed over the horizon (velocity zero); the policy can pass the broadcast
velocities so that a neighbour is predicted at constant velocity (``MPCConfig.predict_neighbours``).  Unused neighbour slots are parked 100 m away.  8f starts at m + 1 = 1, since the
current positions cannot be changed (the reference notes the code's m = 0 row can make the
problem infeasible).  It is written squared, ``|p - p_j|^2 >= (d_safe + eps)^2``, valid because
``d_safe + eps >= 0``.

Solver: ``nlpsol`` on an SX graph with multiple shooting and IPOPT (MUMPS), warm-started from the
previous solution shifted by one step (primal and dual) with ``warm_start_init_point``,
``mu_strategy=adaptive``, ``mu_init=1e-3`` and ``tol=1e-6`` — variant B5 of the performance notes
(about 4 ms per solve here).  A failed solve returns ``ok=False``; the policy then falls back to
the reference input and counts it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .config import MPCConfig

__all__ = ["MPCSolution", "UnicycleMPC"]

_PARK = 100.0


@dataclass(frozen=True)
class MPCSolution:
    """One solve.

    Attributes:
        u: ``(M, 2)`` planned inputs (the first is applied).
        x: ``(M + 1, 3)`` predicted states.
        eps: slack.
        ok: the solver reported success.
        iterations: solver iterations.
    """

    u: np.ndarray
    x: np.ndarray
    eps: float
    ok: bool
    iterations: int


@lru_cache(maxsize=8)
def _build(cfg: MPCConfig, k: int) -> ca.Function:
    m = cfg.horizon
    x = ca.SX.sym("x", 3, m + 1)
    u = ca.SX.sym("u", 2, m)
    eps = ca.SX.sym("eps")
    x0 = ca.SX.sym("x0", 3)
    xr = ca.SX.sym("xr", 3)
    ur = ca.SX.sym("ur", 2)
    nb = ca.SX.sym("nb", 4, k)  # neighbour position and velocity
    q = ca.diag(ca.DM(cfg.q))
    r = ca.diag(ca.DM(cfg.r))
    cost = cfg.w_eps * eps**2
    g = [x[:, 0] - x0]
    dist = []
    for i in range(m):
        xi, ui = x[:, i], u[:, i]
        step = ca.vertcat(ui[0] * ca.cos(xi[2]), ui[0] * ca.sin(xi[2]), ui[1])
        g.append(x[:, i + 1] - (xi + cfg.dt * step))
        ex = x[:, i + 1] - xr
        eu = ui - ur
        cost += ca.mtimes([ex.T, q, ex]) + ca.mtimes([eu.T, r, eu])
        for j in range(k):
            d = x[:2, i + 1] - (nb[:2, j] + (i + 1) * cfg.dt * nb[2:, j])
            dist.append(ca.dot(d, d) - (cfg.d_safe + eps) ** 2)
    w = ca.vertcat(ca.reshape(x, -1, 1), ca.reshape(u, -1, 1), eps)
    p = ca.vertcat(x0, xr, ur, ca.reshape(nb, -1, 1))
    nlp = {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g, *dist)}
    opts = {
        "print_time": False,
        "ipopt": {
            "print_level": 0,
            "sb": "yes",
            "tol": cfg.tol,
            "acceptable_tol": 1e-4,
            "max_iter": cfg.max_iter,
            "mu_strategy": "adaptive",
            "warm_start_init_point": "yes",
            "mu_init": 1e-3,
            "warm_start_bound_push": 1e-6,
            "warm_start_mult_bound_push": 1e-6,
        },
    }
    return ca.nlpsol("deform_mpc", "ipopt", nlp, opts)


class UnicycleMPC:
    """Eq. 8 for one robot, with its own warm start.

    Args:
        config: weights, bounds and horizon.
        num_neighbours: neighbour slots K in the solver.
    """

    def __init__(self, config: MPCConfig, num_neighbours: int) -> None:
        self.config = config
        self.k = max(0, int(num_neighbours))
        self.solver = _build(config, self.k)
        m = config.horizon
        self.nx, self.nu = 3 * (m + 1), 2 * m
        n = self.nx + self.nu + 1
        inf = np.inf
        self.lbx = np.concatenate([np.full(self.nx, -inf), np.tile([0.0, -config.w_max], m), [config.eps_min]])
        self.ubx = np.concatenate([np.full(self.nx, inf), np.tile([config.v_max, config.w_max], m), [0.0]])
        ng = 3 * (m + 1) + self.k * m
        self.lbg = np.concatenate([np.zeros(3 * (m + 1)), np.zeros(self.k * m)])
        self.ubg = np.concatenate([np.zeros(3 * (m + 1)), np.full(self.k * m, inf)])
        self._w0: np.ndarray | None = None
        self._lam_x = np.zeros(n)
        self._lam_g = np.zeros(ng)

    def reset(self) -> None:
        self._w0 = None

    def _initial_guess(self, x0: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        m = self.config.horizon
        xs = np.empty((m + 1, 3))
        xs[0] = x0
        for i in range(m):  # roll out the reference input
            th = xs[i, 2]
            xs[i + 1] = xs[i] + self.config.dt * np.array([u_ref[0] * np.cos(th), u_ref[0] * np.sin(th), u_ref[1]])
        us = np.tile(u_ref, (m, 1))
        return np.concatenate([xs.ravel(), us.ravel(), [0.0]])

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray, neighbours: np.ndarray) -> MPCSolution:
        """Solve Eq. 8 from state ``x0 (3,)`` towards ``x_ref (3,)`` with ``u_ref (2,)``.

        Args:
            neighbours: ``(k, 2)`` positions or ``(k, 4)`` positions and velocities (k <= K, the
                nearest first); with velocities the neighbours are predicted at constant velocity.
        """
        cfg = self.config
        m = cfg.horizon
        nb = np.zeros((self.k, 4))
        nb[:, :2] = np.asarray(x0[:2]) + _PARK
        nbs = np.asarray(neighbours, float)
        nbs = nbs.reshape(len(nbs), -1)[: self.k] if nbs.size else np.zeros((0, 4))
        nb[: len(nbs), : nbs.shape[1]] = nbs
        u_ref = np.clip(np.asarray(u_ref, float), [0.0, -cfg.w_max], [cfg.v_max, cfg.w_max])
        p = np.concatenate([x0, x_ref, u_ref, nb.ravel()])
        cold = self._w0 is None
        w0 = self._initial_guess(np.asarray(x0, float), u_ref) if cold else self._w0.copy()
        if not cold:
            w0[:3] = x0
        args = dict(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        if not cold:
            args.update(lam_x0=self._lam_x, lam_g0=self._lam_g)
        try:
            sol = self.solver(**args)
            stats = self.solver.stats()
            ok = bool(stats.get("success", False))
            iters = int(stats.get("iter_count", -1))
        except RuntimeError:
            self._w0 = None
            return MPCSolution(np.tile(u_ref, (m, 1)), np.tile(x0, (m + 1, 1)), 0.0, False, -1)
        w = np.asarray(sol["x"]).ravel()
        xs = w[: self.nx].reshape(m + 1, 3)
        us = w[self.nx : self.nx + self.nu].reshape(m, 2)
        eps = float(w[-1])
        if not np.all(np.isfinite(w)):
            self._w0 = None
            return MPCSolution(np.tile(u_ref, (m, 1)), np.tile(x0, (m + 1, 1)), 0.0, False, iters)
        # shift by one step for the next warm start
        xs_s = np.vstack([xs[1:], xs[-1:]])
        us_s = np.vstack([us[1:], us[-1:]])
        self._w0 = np.concatenate([xs_s.ravel(), us_s.ravel(), [eps]])
        lam_x = np.asarray(sol["lam_x"]).ravel()
        lam_g = np.asarray(sol["lam_g"]).ravel()
        self._lam_x = lam_x
        self._lam_g = lam_g
        if not ok:
            self._w0 = None
        us = np.clip(us, [0.0, -cfg.w_max], [cfg.v_max, cfg.w_max])
        return MPCSolution(us, xs, eps, ok, iters)
