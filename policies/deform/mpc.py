"""The consensus MPC of Eq. 8, built once as a parametric CasADi solver.

For robot i, over the horizon m = 0..M-1 (Table I: M = 40, t_k = 0.1 s)::

    min   sum_m |x_{m+1} - x_r|_Q^2 + |u_m - u_r|_R^2 + w_eps eps^2           (8a)
    s.t.  x_{m+1} = x_m + t_k f(x_m, u_m)   (forward-Euler unicycle, Eq. 1)    (8b)
          0 <= v_m <= v_max,  |w_m| <= w_max   on every step                    (8c, 8d)
          eps_th <= eps <= 0                                                   (8e)
          |p_{m+1} - p_j| >= d_safe + eps   for the neighbours j               (8f)
          a_j . p_{m+1} >= b_j   for m + 1 <= hard_steps                      (8f, hard; ours)

Parameters (one solver serves every robot): the initial state x_0, the reference state x_r
(Eq. 6) and input u_r (Eq. 7), and ``K`` neighbours' positions and velocities.  The paper holds
the neighbours fixed over the horizon (velocity zero); the policy can pass the broadcast
velocities so that a neighbour is predicted at constant velocity (``MPCConfig.predict_neighbours``).  Unused neighbour slots are parked 100 m away.  8f starts at m + 1 = 1, since the
current positions cannot be changed (the reference notes the code's m = 0 row can make the
problem infeasible).  It is written squared, ``|p - p_j|^2 >= (d_safe + eps)^2``, valid because
``d_safe + eps >= 0``.

The hard rows (``MPCConfig.hard_steps`` > 0; 0 is the paper's problem) keep the robot on its
own side of a separating half-plane between it and each neighbour for the first steps: with
``n`` the unit vector from neighbour j to robot i, ``d = |p_i - p_j|`` now,
``a_j = n`` and ``b_j = n . (p_i + p_j) / 2 + min(d_safe + 2 hard_margin, d) / 2``.  Standing
still satisfies it, so the problem stays feasible; and when both robots of a pair keep to their
half-planes they end the step at least ``min(d_safe, d)`` apart — d_safe holds once reached, and
a pair inside it never closes in.  The slack constraint of Eq. 8f still shapes the later steps.

Solvers (``MPCConfig.solver``), both ``nlpsol`` on an SX graph with multiple shooting:

* ``"ipopt"`` (the paper-literal and released-code profiles): IPOPT (MUMPS), warm-started from
  the previous solution shifted by one step (primal and dual) with ``warm_start_init_point``,
  ``mu_strategy=adaptive``, ``mu_init=1e-3`` — variant B5 of the performance notes — with
  ``tol=1e-4``.
* ``"fatrop"`` (the default since expert 0.5.0): fatrop, an interior point method that
  factorises the problem's stage structure by a Riccati recursion, on the same problem written
  in stage order (:func:`_build_stagewise`: the single slack carried as a constant state), with
  a primal warm start (fatrop takes no dual one) that counts because the barrier starts low
  (``fatrop_mu_init``) and the start is hardly pushed off the bounds (``fatrop_bound_push``).
  Converged (tol 1e-8, without the hard rows), the two give the same plan: every input and
  state within 2e-3 and the slack within 1e-4 on 6 random problems
  (``tests/test_deform_stages.py``); at the default tol 1e-4 they are not compared, and in
  closed loop their episodes differ.  fatrop is the faster here:
  profiled on a 2-core AMD EPYC (no committed rows), an IPOPT solve of this size cost about
  1.4 ms even for one iteration and 0.5-1 ms per iteration, spread over MUMPS, IPOPT's own
  vector operations and memory allocation, while the functions' evaluations took 0.1-0.5 ms
  of a whole solve.

A failed solve returns ``ok=False``; the policy then falls back to ``MPCConfig.fallback`` and
counts it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from .config import MPCConfig

__all__ = ["MPCSolution", "UnicycleMPC", "separating_half_plane"]

_PARK = 100.0


@dataclass(frozen=True)
class MPCSolution:
    """One solve.

    Attributes:
        u: ``(M, 2)`` planned inputs (the first is applied).
        x: ``(M + 1, 3)`` predicted states.
        eps: slack.
        ok: the solver reported success, or (``MPCConfig.accept_at_cap``) stopped at its
            iteration cap with a first step that keeps every hard row.
        iterations: solver iterations.
        capped: stopped at the iteration cap (and accepted).
    """

    u: np.ndarray
    x: np.ndarray
    eps: float
    ok: bool
    iterations: int
    capped: bool = False


@lru_cache(maxsize=8)
def _build_stagewise(cfg: MPCConfig, k: int, solver: str) -> tuple[ca.Function, tuple[bool, ...]]:
    """Eq. 8 in stage order (what fatrop needs), the same problem as :func:`_build`, and which
    of its constraint rows are equalities.

    The single slack of Eq. 8e is carried as a fourth state that the model keeps constant,
    ``eps_{m+1} = eps_m``, with its free initial value: the problem is the paper's (one slack
    for the whole horizon, weighted once), and every row touches one stage only.
    w = [s_0, u_0, s_1, u_1, ..., s_M] with s_m = (x, y, theta, eps) and u_m = (v, w);
    constraints in stage order [gap_0, initial condition and 8f of stage 0, gap_1, 8f of stage
    1, ...], 8f written on the next state f(x_m, u_m) so that it touches only stage m.
    ``solver``: ``"fatrop"`` (with :attr:`MPCConfig.fatrop_mu_init` and the bound pushes, for a
    primal warm start) or ``"ipopt"`` (to compare the two on the same NLP).
    """
    m = cfg.horizon
    ss = [ca.SX.sym(f"s{i}", 4) for i in range(m + 1)]
    us = [ca.SX.sym(f"u{i}", 2) for i in range(m)]
    x0 = ca.SX.sym("x0", 3)
    xr = ca.SX.sym("xr", 3)
    ur = ca.SX.sym("ur", 2)
    nb = ca.SX.sym("nb", 4, k)
    hp = ca.SX.sym("hp", 3, k)
    q = ca.diag(ca.DM(cfg.q))
    r = ca.diag(ca.DM(cfg.r))
    cost = cfg.w_eps * ss[0][3] ** 2
    g, eq = [], []
    for i in range(m):
        si, ui = ss[i], us[i]
        nxt = si[:3] + cfg.dt * ca.vertcat(ui[0] * ca.cos(si[2]), ui[0] * ca.sin(si[2]), ui[1])
        g.append(ss[i + 1] - ca.vertcat(nxt, si[3]))
        eq += [True] * 4
        if i == 0:
            g.append(si[:3] - x0)
            eq += [True] * 3
        for j in range(k):
            d = nxt[:2] - (nb[:2, j] + (i + 1) * cfg.dt * nb[2:, j])
            g.append(ca.dot(d, d) - (cfg.d_safe + si[3]) ** 2)
            eq.append(False)
        if i < cfg.hard_steps:
            for j in range(k):
                g.append(ca.dot(hp[:2, j], nxt[:2]) - hp[2, j])
                eq.append(False)
        ex = nxt - xr
        eu = ui - ur
        cost += ca.mtimes([ex.T, q, ex]) + ca.mtimes([eu.T, r, eu])
    w = ca.vertcat(*[v for pair in zip(ss[:-1], us) for v in pair], ss[-1])
    p = ca.vertcat(x0, xr, ur, ca.reshape(nb, -1, 1), ca.reshape(hp, -1, 1))
    nlp = {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g)}
    if solver == "fatrop":
        fopts = {"print_level": 0, "tol": cfg.tol, "max_iter": cfg.max_iter, "mu_init": cfg.fatrop_mu_init,
                 "bound_push": cfg.fatrop_bound_push, "bound_frac": cfg.fatrop_bound_push}
        opts = {"print_time": False, "expand": True, "structure_detection": "auto", "equality": eq, "fatrop": fopts}
        return ca.nlpsol("deform_mpc_fatrop", "fatrop", nlp, opts), tuple(eq)
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": cfg.tol, "max_iter": cfg.max_iter, "mu_strategy": "adaptive"}}
    return ca.nlpsol("deform_mpc_stagewise", "ipopt", nlp, opts), tuple(eq)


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
    hp = ca.SX.sym("hp", 3, k)  # separating half-planes: normal, offset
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
    hard = [ca.dot(hp[:2, j], x[:2, i + 1]) - hp[2, j] for i in range(min(cfg.hard_steps, m)) for j in range(k)]
    w = ca.vertcat(ca.reshape(x, -1, 1), ca.reshape(u, -1, 1), eps)
    p = ca.vertcat(x0, xr, ur, ca.reshape(nb, -1, 1), ca.reshape(hp, -1, 1))
    nlp = {"x": w, "p": p, "f": cost, "g": ca.vertcat(*g, *dist, *hard)}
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


def separating_half_plane(p_i: np.ndarray, p_j: np.ndarray, d_safe: float, margin: float = 0.0) -> np.ndarray:
    """Robot i's side of the pair (i, j): ``(a_x, a_y, b)`` with ``a . p >= b`` (m).

    ``a`` is the unit vector from ``p_j`` to ``p_i`` and the boundary lies ``min(d_safe + 2
    margin, d) / 2`` from the midpoint, on i's side, with ``d = |p_i - p_j|``; ``p_i`` itself
    satisfies it (module docstring).  Coincident robots get ``a = (1, 0)``.
    """
    p_i, p_j = np.asarray(p_i, float), np.asarray(p_j, float)
    e = p_i - p_j
    d = float(np.hypot(e[0], e[1]))
    a = e / d if d > 1e-9 else np.array([1.0, 0.0])
    b = float(a @ (0.5 * (p_i + p_j))) + 0.5 * min(d_safe + 2.0 * margin, d)
    return np.array([a[0], a[1], b])


class UnicycleMPC:
    """Eq. 8 for one robot, with its own warm start.

    Args:
        config: weights, bounds, horizon and solver (``"ipopt"``: the paper's problem in the
            reference layout; ``"fatrop"`` or ``"ipopt_stagewise"``: the same problem in stage
            order, its single slack carried as a constant state, one copy per stage).
        num_neighbours: neighbour slots K in the solver.
    """

    def __init__(self, config: MPCConfig, num_neighbours: int) -> None:
        self.config = config
        self.k = max(0, int(num_neighbours))
        m = config.horizon
        inf = np.inf
        self.stagewise = config.solver in ("fatrop", "ipopt_stagewise")
        if config.solver == "ipopt":
            self.solver = _build(config, self.k)
            nw = 3 * (m + 1) + 2 * m + 1
            self.ix = np.arange(3 * (m + 1)).reshape(m + 1, 3)
            self.iu = 3 * (m + 1) + np.arange(2 * m).reshape(m, 2)
            self.ie = np.array([nw - 1])
            ng = 3 * (m + 1) + self.k * m + self.k * min(config.hard_steps, m)
            eq = np.r_[np.ones(3 * (m + 1), bool), np.zeros(ng - 3 * (m + 1), bool)]
        elif self.stagewise:
            self.solver, rows = _build_stagewise(config, self.k, "fatrop" if config.solver == "fatrop" else "ipopt")
            nw = 6 * m + 4
            base = np.arange(m) * 6
            self.ix = np.vstack([base[:, None] + np.arange(3), [[6 * m, 6 * m + 1, 6 * m + 2]]])
            self.iu = base[:, None] + 4 + np.arange(2)
            self.ie = np.r_[base + 3, 6 * m + 3]  # the slack, one copy per stage (all equal)
            eq = np.array(rows, bool)  # the builder's own equality pattern
            ng = len(eq)
        else:
            raise ValueError(f"MPCConfig.solver must be 'ipopt', 'fatrop' or 'ipopt_stagewise', got {config.solver!r}")
        self.nw = nw
        self.lbx, self.ubx = np.full(nw, -inf), np.full(nw, inf)
        self.lbx[self.iu[:, 0]], self.ubx[self.iu[:, 0]] = 0.0, config.v_max
        self.lbx[self.iu[:, 1]], self.ubx[self.iu[:, 1]] = -config.w_max, config.w_max
        self.lbx[self.ie], self.ubx[self.ie] = config.eps_min, 0.0
        self.lbg = np.zeros(ng)
        self.ubg = np.where(eq, 0.0, inf)
        self._bounds = {k: ca.DM(v) for k, v in (("lbx", self.lbx), ("ubx", self.ubx), ("lbg", self.lbg), ("ubg", self.ubg))}
        self._w0: np.ndarray | None = None
        self._lam_x = np.zeros(nw)
        self._lam_g = np.zeros(ng)

    def reset(self) -> None:
        self._w0 = None

    def take_warm_start(self, other: UnicycleMPC, slots: list[int] | None = None) -> None:
        """Continue from ``other``'s last solution (the same horizon; ``other`` may be ``self``).

        Args:
            slots: for each neighbour slot of this solver, the slot of ``other`` that held the
                same neighbour, or -1 for a neighbour new to it; its rows' duals are carried
                over (IPOPT on the reference layout only; fatrop takes no dual start) and the
                others start at zero.  None: no dual is carried over.
        """
        if other._w0 is None or other.nw != self.nw:
            return
        lam = np.zeros_like(self._lam_g)
        if slots is not None and self.config.solver == "ipopt":
            m = self.config.horizon
            h = min(self.config.hard_steps, m)
            base = 3 * (m + 1)
            lam[:base] = other._lam_g[:base]
            for j_new, j_old in enumerate(slots):
                if 0 <= j_old < other.k:
                    lam[base + np.arange(m) * self.k + j_new] = other._lam_g[base + np.arange(m) * other.k + j_old]
                    lam[base + m * self.k + np.arange(h) * self.k + j_new] = other._lam_g[base + m * other.k + np.arange(h) * other.k + j_old]
        self._w0 = other._w0.copy()
        self._lam_x = other._lam_x.copy()
        self._lam_g = lam

    def _pack(self, xs: np.ndarray, us: np.ndarray, eps: np.ndarray) -> np.ndarray:
        w = np.zeros(self.nw)
        w[self.ix] = xs
        w[self.iu] = us
        w[self.ie] = eps
        return w

    def _initial_guess(self, x0: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        m = self.config.horizon
        xs = np.empty((m + 1, 3))
        xs[0] = x0
        for i in range(m):  # roll out the reference input
            th = xs[i, 2]
            xs[i + 1] = xs[i] + self.config.dt * np.array([u_ref[0] * np.cos(th), u_ref[0] * np.sin(th), u_ref[1]])
        return self._pack(xs, np.tile(u_ref, (m, 1)), np.zeros(len(self.ie)))

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray, neighbours: np.ndarray, half_planes: np.ndarray | None = None) -> MPCSolution:
        """Solve Eq. 8 from state ``x0 (3,)`` towards ``x_ref (3,)`` with ``u_ref (2,)``.

        Args:
            neighbours: ``(k, 2)`` positions or ``(k, 4)`` positions and velocities (k <= K, the
                nearest first); with velocities the neighbours are predicted at constant velocity.
            half_planes: ``(h, 3)`` rows ``(a_x, a_y, b)``: the hard rows ``a . p >= b`` (m) on
                the first ``hard_steps`` steps (h <= K; see :func:`separating_half_plane`).
                None or fewer rows: the other slots are inactive.
        """
        cfg = self.config
        m = cfg.horizon
        x0 = np.asarray(x0, float)
        nb = np.zeros((self.k, 4))
        nb[:, :2] = x0[:2] + _PARK
        nbs = np.asarray(neighbours, float)
        nbs = nbs.reshape(len(nbs), -1)[: self.k] if nbs.size else np.zeros((0, 4))
        nb[: len(nbs), : nbs.shape[1]] = nbs
        hp = np.zeros((self.k, 3))
        hp[:, 0], hp[:, 2] = 1.0, x0[0] - _PARK  # inactive: x >= x0 - 100
        if half_planes is not None and len(half_planes):
            h = np.asarray(half_planes, float).reshape(-1, 3)[: self.k]
            hp[: len(h)] = h
        u_ref = np.clip(np.asarray(u_ref, float), [0.0, -cfg.w_max], [cfg.v_max, cfg.w_max])
        p = np.concatenate([x0, x_ref, u_ref, nb.ravel(), hp.ravel()])
        fallback = MPCSolution(np.tile(u_ref, (m, 1)), np.tile(x0, (m + 1, 1)), 0.0, False, -1)
        cold = self._w0 is None
        w0 = self._initial_guess(x0, u_ref) if cold else self._w0.copy()
        w0[self.ix[0]] = x0
        args = dict(x0=w0, p=p, **self._bounds)
        if not cold and cfg.solver == "ipopt":
            args.update(lam_x0=self._lam_x, lam_g0=self._lam_g)
        try:
            sol = self.solver(**args)
            stats = self.solver.stats()
            ok = bool(stats.get("success", False))
            iters = int(stats.get("iter_count", -1))
        except RuntimeError:
            self._w0 = None
            return fallback
        w = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(w)):
            self._w0 = None
            return fallback
        xs, us, eps = w[self.ix], w[self.iu], w[self.ie]
        capped = False
        # IPOPT names its cap; fatrop returns one code for every failure, and a solve it stops at
        # its cap has taken max_iter + 1 iterations (it tests the cap before counting), so a
        # failure within the cap is not taken for one at it
        at_cap = stats.get("return_status") == "Maximum_Iterations_Exceeded" or (cfg.solver == "fatrop" and iters > cfg.max_iter)
        if not ok and cfg.accept_at_cap and at_cap:
            ok = capped = self._first_step_keeps(x0, us[0], hp)
        # shift by one step for the next warm start
        self._w0 = self._pack(np.vstack([xs[1:], xs[-1:]]), np.vstack([us[1:], us[-1:]]), np.r_[eps[1:], eps[-1:]])
        self._lam_x = np.asarray(sol["lam_x"]).ravel()
        self._lam_g = np.asarray(sol["lam_g"]).ravel()
        if not ok:
            self._w0 = None
        us = np.clip(us, [0.0, -cfg.w_max], [cfg.v_max, cfg.w_max])
        return MPCSolution(us, xs, float(eps.min()), ok, iters, capped)

    def _first_step_keeps(self, x0: np.ndarray, u0: np.ndarray, planes: np.ndarray) -> bool:
        """Whether the first input ``u0`` (clipped to its bounds) keeps every hard row ``a . p_1
        >= b`` on the model's first step from ``x0`` (to 1e-9 m): then an unconverged solve is
        as safe to apply as a converged one (``MPCConfig.accept_at_cap``)."""
        cfg = self.config
        v = float(np.clip(u0[0], 0.0, cfg.v_max))
        p1 = x0[:2] + cfg.dt * v * np.array([np.cos(x0[2]), np.sin(x0[2])])
        if cfg.hard_steps <= 0 or not len(planes):
            return True
        return bool(np.all(planes[:, :2] @ p1 - planes[:, 2] >= -1e-9))
