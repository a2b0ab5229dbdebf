"""A compiled stand-in for the pymunk world: ``dynamics="kinematic"`` of the envs.

:class:`deform_env.physics.World` steps a pymunk space: each robot is a dynamic disc pulled
onto its unicycle command by a pivot and a gear joint from a kinematic control body (force and
torque capped), 5 sub-steps per control period, 20 solver iterations.  :class:`KinematicWorld`
computes the same model in one numba kernel per period, for one world or for B worlds at once
(:class:`KinematicBatch`, :class:`deform_env.vector.VectorFormationEnv`), without pymunk:

=====================  ==========================================================================
part                   how it is computed here
=====================  ==========================================================================
free motion            Chipmunk's own arithmetic, operation by operation: the position update with
                       the last sub-step's velocity, then the cached joint impulses and 20 rounds
                       of the pivot joint (relative velocity through an identity mass tensor,
                       accumulated impulse clamped to ``drive_force * h``) and the gear joint
                       (clamped to ``drive_torque * h``).  Without contacts every pose, velocity
                       and joint impulse is pymunk's, bit for bit (tested over whole episodes).
contacts               disc against capsule (walls, cylinders), box, the bounds and the other
                       robots; one contact point per pair, no friction, no restitution, solved
                       with the joints by sequential impulses as Chipmunk does (normal impulse
                       and a separate bias impulse for the overlap beyond ``collision_slop``,
                       each accumulated and kept >= 0, the normal one warm-started from the
                       pair's last sub-step; the bias velocity moves the robot at the next
                       sub-step, the next period's first included, as Chipmunk's ``v_bias``).
                       Chipmunk's polygon (box) collision detection and its warm start of a
                       pair that touches again within three sub-steps are not reproduced, so
                       with contacts the result is close to pymunk's (in some replays to
                       rounding), not equal (the tolerance is tested in ``tests/test_kinematic.py`` and
                       measured by ``benchmarks/kinematic_validation.py``).
collision events       Chipmunk's ``begin`` / ``separate`` rule: a pair begins when it first
                       overlaps in a sub-step and separates in the first sub-step it does not;
                       an event counts when it begins at least ``event_gap`` after it last
                       separated (as :class:`~deform_env.physics.World` counts them).
=====================  ==========================================================================

Units: m, s, rad, kg; velocities m/s and rad/s; impulses N s and N m s.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .geometry import ObstacleSet
from .physics import PhysicsConfig, RobotConfig

__all__ = ["KinematicWorld", "KinematicBatch", "constants"]

_DBL_MIN = float(np.finfo(np.float64).tiny)  # Chipmunk's CPFLOAT_MIN (cpvnormalize's guard)


def constants(robot: RobotConfig, config: PhysicsConfig) -> np.ndarray:
    """``(10,)`` float64 the kernel's constants, as Chipmunk derives them from pymunk's settings:
    sub-step h (s), m_inv (1/kg), the pivot's mass tensor entry, i_inv (1/(kg m^2)), the gear's
    iSum, the pivot's and the gear's impulse caps (N s, N m s), collision slop (m), bias
    coefficient, robot radius (m)."""
    h = config.dt / config.substeps
    m_inv = 1.0 / robot.mass
    moment = robot.mass * (0.5 * (0.0 * 0.0 + robot.radius * robot.radius) + 0.0)  # cpMomentForCircle(m, 0, r, 0)
    i_inv = 1.0 / moment
    m_sum = 0.0 + m_inv  # the control body is kinematic (m_inv 0)
    k_a = m_sum * (1.0 / (m_sum * m_sum - 0.0 * 0.0))
    i_sum = 1.0 / (0.0 * 1.0 + 1.0 * i_inv)
    return np.array([h, m_inv, k_a, i_inv, i_sum, robot.drive_force * h, robot.drive_torque * h, config.collision_slop,
                     1.0 - math.pow(config.collision_bias, h), robot.radius])


@nb.njit(cache=True, inline="always")
def _closest_on_capsule(x, y, ax, ay, bx, by):  # pragma: no cover - compiled
    ex, ey = bx - ax, by - ay
    ll = ex * ex + ey * ey
    t = 0.0
    if ll > 0.0:
        t = ((x - ax) * ex + (y - ay) * ey) / ll
        t = min(max(t, 0.0), 1.0)
    return ax + t * ex, ay + t * ey


@nb.njit(cache=True, inline="always")
def _disc_contact(out, m, kind, i, j, dx, dy, rr):  # pragma: no cover - compiled
    """Row m of ``out`` for a disc pair whose centres are ``(dx, dy)`` apart (from j's to i's
    for a static shape, from i's to j's for two robots) if they overlap (``rr``: the sum of the
    radii); returns the next row."""
    d2 = dx * dx + dy * dy
    if d2 >= rr * rr:
        return m
    d = math.sqrt(d2)
    nx, ny = (dx / d, dy / d) if d > 0.0 else (1.0, 0.0)
    out[m, 0], out[m, 1], out[m, 2], out[m, 3], out[m, 4], out[m, 5] = kind, i, j, nx, ny, d - rr
    return m + 1


@nb.njit(cache=True, _nrt=False)
def _contacts(n, p, caps, boxes, bounds, radius, out):  # pragma: no cover - compiled
    """The overlapping pairs of one world's robots ``p (N, 2)``: rows of ``out`` ``[kind, i, j,
    nx, ny, dist]`` (kind 0: robot i against static shape j; 1: robots i < j; the normal points
    towards robot i from the shape, towards j from i; dist < 0 the overlap, m).  Static shapes
    are numbered capsules, then boxes, then the bounds' four sides.  Returns the count."""
    m = 0
    nc, nb_ = caps.shape[0], boxes.shape[0]
    for i in range(n):
        x, y = p[i, 0], p[i, 1]
        for c in range(nc):
            qx, qy = _closest_on_capsule(x, y, caps[c, 0], caps[c, 1], caps[c, 2], caps[c, 3])
            m = _disc_contact(out, m, 0.0, i, c, x - qx, y - qy, radius + caps[c, 4])
        for b in range(nb_):
            cx, cy, hx, hy, co, si = boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3], boxes[b, 4], boxes[b, 5]
            rx, ry = x - cx, y - cy
            lx, ly = rx * co + ry * si, -rx * si + ry * co
            qx, qy = min(max(lx, -hx), hx), min(max(ly, -hy), hy)
            if qx != lx or qy != ly:  # outside the box
                dx, dy = lx - qx, ly - qy
                d2 = dx * dx + dy * dy
                if d2 >= radius * radius:
                    continue
                d = math.sqrt(d2)
                lnx, lny, dist = dx / d, dy / d, d - radius
            else:  # the centre inside: out through the nearest face
                fx, fy = hx - abs(lx), hy - abs(ly)
                if fx < fy:
                    lnx, lny, dist = (1.0 if lx >= 0 else -1.0), 0.0, -fx - radius
                else:
                    lnx, lny, dist = 0.0, (1.0 if ly >= 0 else -1.0), -fy - radius
            out[m, 0], out[m, 1], out[m, 2] = 0.0, i, nc + b
            out[m, 3], out[m, 4], out[m, 5] = lnx * co - lny * si, lnx * si + lny * co, dist
            m += 1
        for k in range(4):  # the bounds: x >= x0, y >= y0, x <= x1, y <= y1
            if k == 0:
                dist, nx, ny = x - bounds[0, 0] - radius, 1.0, 0.0
            elif k == 1:
                dist, nx, ny = y - bounds[0, 1] - radius, 0.0, 1.0
            elif k == 2:
                dist, nx, ny = bounds[1, 0] - x - radius, -1.0, 0.0
            else:
                dist, nx, ny = bounds[1, 1] - y - radius, 0.0, -1.0
            if dist < 0.0:
                out[m, 0], out[m, 1], out[m, 2], out[m, 3], out[m, 4], out[m, 5] = 0.0, i, nc + nb_ + k, nx, ny, dist
                m += 1
    rr = 2.0 * radius
    for i in range(n):
        for j in range(i + 1, n):
            m = _disc_contact(out, m, 1.0, i, j, p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], rr)
    return m


@nb.njit(cache=True, _nrt=False)
def _pivot(v, jp, i, cx, cy, k_a, m_inv, jmax):  # pragma: no cover - compiled
    """One round of robot i's pivot joint (Chipmunk's cpPivotJoint applyImpulse, r1 = r2 = 0)."""
    vrx, vry = v[i, 0] - cx, v[i, 1] - cy
    jx, jy = (0.0 - vrx) * k_a, (0.0 - vry) * k_a
    ox, oy = jp[i, 0], jp[i, 1]
    ax, ay = ox + jx, oy + jy
    if ax * ax + ay * ay > jmax * jmax:  # cpvclamp: cpvnormalize (with its CPFLOAT_MIN) times the cap
        inv = 1.0 / (math.sqrt(ax * ax + ay * ay) + _DBL_MIN)
        ax, ay = ax * inv * jmax, ay * inv * jmax
    jp[i, 0], jp[i, 1] = ax, ay
    v[i, 0] += (ax - ox) * m_inv
    v[i, 1] += (ay - oy) * m_inv


@nb.njit(cache=True, _nrt=False)
def _gear(w, jg, i, cw, i_sum, i_inv, jmax):  # pragma: no cover - compiled
    """One round of robot i's gear joint (Chipmunk's cpGearJoint applyImpulse, ratio 1, phase 0)."""
    wr = w[i] * 1.0 - cw
    j = (0.0 - wr) * i_sum
    old = jg[i]
    acc = old + j
    acc = acc if acc > -jmax else -jmax  # cpfclamp: cpfmin(cpfmax(f, lo), hi)
    acc = acc if acc < jmax else jmax
    jg[i] = acc
    w[i] += (acc - old) * i_inv


# the state arrays of a batch (and of one world), in this order
_STATE = ("p", "a", "v", "w", "jp", "jg", "touch_o", "last_o", "jn_o", "touch_r", "last_r", "jn_r", "clock", "ev_o", "ev_r", "vb")


@nb.njit(cache=True, nogil=True)
def _scratch(n, shapes):  # pragma: no cover - compiled
    """The work arrays of :func:`_world_period` for worlds of n robots and up to ``shapes``
    static shapes: the contacts (kind, i, j, nx, ny, dist, bias, normal mass, jn, jbias), the
    control bodies' velocities, the pairs overlapping in a sub-step, the robots in some contact."""
    return (np.empty((n * shapes + n * (n - 1) // 2, 10)), np.zeros((n, 2)), np.empty((n, shapes), np.bool_), np.empty((n, n), np.bool_),
            np.empty(n, np.bool_))


@nb.njit(cache=True, nogil=True, _nrt=False)
def _world_period(n, p, a, v, w, jp, jg, cmd_v, cmd_w, caps, boxes, bounds, touch_o, last_o, jn_o, touch_r, last_r, jn_r, clock, ev_o,
                  ev_r, vb, cst, substeps, iterations, event_gap, scratch):  # pragma: no cover - compiled
    """One control period of one world of n robots (its rows of the state arrays), in the work
    arrays of :func:`_scratch` (their contents do not matter)."""
    h, m_inv, k_a, i_inv, i_sum, jmax_p, jmax_g, slop, bias_coef = cst[0], cst[1], cst[2], cst[3], cst[4], cst[5], cst[6], cst[7], cst[8]
    radius = cst[9]
    ns = caps.shape[0] + boxes.shape[0] + 4
    # the bias velocities ``vb`` (the contacts' overlap correction) are state: Chipmunk moves a
    # body by the last sub-step's bias velocity at the next one, the first of the next period
    # included
    con_all, body, now_all, now_r, involved = scratch
    con = con_all[: n * ns + n * (n - 1) // 2]
    now_o = now_all[:, :ns]
    for i in range(n):
        ev_o[i] = 0
        ev_r[i] = 0
    for _ in range(substeps):
        # the control bodies from the commands at the current headings (World.step's order)
        for i in range(n):
            th = a[i]
            body[i, 0] = cmd_v[i] * np.cos(th)
            body[i, 1] = cmd_v[i] * np.sin(th)
        # positions (cpBodyUpdatePosition: the last velocities plus the bias velocities)
        for i in range(n):
            p[i, 0] = p[i, 0] + (v[i, 0] + vb[i, 0]) * h
            p[i, 1] = p[i, 1] + (v[i, 1] + vb[i, 1]) * h
            a[i] = a[i] + (w[i] + 0.0) * h
            vb[i, 0], vb[i, 1] = 0.0, 0.0
        t = clock[0]
        m = _contacts(n, p, caps, boxes, bounds, radius, con)
        if m > 0 or touch_o.any() or touch_r.any():
            # begin / separate (the handlers of World: an event when apart for event_gap or more)
            now_o[:] = False
            now_r[:] = False
            for c in range(m):
                i, j = int(con[c, 1]), int(con[c, 2])
                if con[c, 0] == 0.0:
                    now_o[i, j] = True
                    if not touch_o[i, j]:
                        if t - last_o[i, j] >= event_gap:
                            ev_o[i] += 1
                        last_o[i, j] = np.inf
                        jn_o[i, j] = 0.0
                else:
                    now_r[i, j] = True
                    if not touch_r[i, j]:
                        if t - last_r[i, j] >= event_gap:
                            ev_r[i] += 1
                            ev_r[j] += 1
                        last_r[i, j] = np.inf
                        jn_r[i, j] = 0.0
            for i in range(n):
                for j in range(ns):
                    if touch_o[i, j] and not now_o[i, j]:
                        last_o[i, j] = t
                        jn_o[i, j] = 0.0
                    touch_o[i, j] = now_o[i, j]
                for j in range(i + 1, n):
                    if touch_r[i, j] and not now_r[i, j]:
                        last_r[i, j] = t
                        jn_r[i, j] = 0.0
                    touch_r[i, j] = now_r[i, j]
        # contact pre-step: bias velocity, effective mass, the cached normal impulse (applied)
        for c in range(m):
            i, j = int(con[c, 1]), int(con[c, 2])
            nx, ny = con[c, 3], con[c, 4]
            con[c, 6] = -bias_coef * min(0.0, con[c, 5] + slop) / h
            con[c, 9] = 0.0
            if con[c, 0] == 0.0:
                con[c, 7] = 1.0 / m_inv
                jn = con[c, 8] = jn_o[i, j]
                v[i, 0] += nx * jn * m_inv
                v[i, 1] += ny * jn * m_inv
            else:
                con[c, 7] = 1.0 / (m_inv + m_inv)
                jn = con[c, 8] = jn_r[i, j]
                v[i, 0] -= nx * jn * m_inv
                v[i, 1] -= ny * jn * m_inv
                v[j, 0] += nx * jn * m_inv
                v[j, 1] += ny * jn * m_inv
        # the joints' cached impulses (dt_coef = 1 between equal sub-steps)
        for i in range(n):
            v[i, 0] = v[i, 0] + jp[i, 0] * 1.0 * m_inv
            v[i, 1] = v[i, 1] + jp[i, 1] * 1.0 * m_inv
            w[i] += jg[i] * 1.0 * i_inv
        # the solver rounds: every contact, then every joint.  A robot in no contact is on its
        # own (its joints touch only it), and a round that leaves its velocities and joint
        # impulses as they were leaves them so for every later round (the same inputs), so its
        # rounds are run alone and the rest skipped (the same bits as Chipmunk's 20 rounds)
        involved[:] = False
        for c in range(m):
            involved[int(con[c, 1])] = True
            if con[c, 0] != 0.0:
                involved[int(con[c, 2])] = True
        for i in range(n):
            if involved[i]:
                continue
            for _ in range(iterations):
                vx, vy, wi, ax, ay, gi = v[i, 0], v[i, 1], w[i], jp[i, 0], jp[i, 1], jg[i]
                _pivot(v, jp, i, body[i, 0], body[i, 1], k_a, m_inv, jmax_p)
                _gear(w, jg, i, cmd_w[i], i_sum, i_inv, jmax_g)
                if v[i, 0] == vx and v[i, 1] == vy and w[i] == wi and jp[i, 0] == ax and jp[i, 1] == ay and jg[i] == gi:
                    break
        for _ in range(iterations if m > 0 else 0):
            for c in range(m):
                i, j = int(con[c, 1]), int(con[c, 2])
                nx, ny = con[c, 3], con[c, 4]
                if con[c, 0] == 0.0:
                    vbn = vb[i, 0] * nx + vb[i, 1] * ny
                    vrn = v[i, 0] * nx + v[i, 1] * ny
                else:
                    vbn = (vb[j, 0] - vb[i, 0]) * nx + (vb[j, 1] - vb[i, 1]) * ny
                    vrn = (v[j, 0] - v[i, 0]) * nx + (v[j, 1] - v[i, 1]) * ny
                old = con[c, 9]
                con[c, 9] = max(old + (con[c, 6] - vbn) * con[c, 7], 0.0)
                db = (con[c, 9] - old) * m_inv
                old = con[c, 8]
                con[c, 8] = max(old - vrn * con[c, 7], 0.0)
                dn = (con[c, 8] - old) * m_inv
                if con[c, 0] != 0.0:
                    vb[i, 0] -= nx * db
                    vb[i, 1] -= ny * db
                    v[i, 0] -= nx * dn
                    v[i, 1] -= ny * dn
                    i = j
                vb[i, 0] += nx * db
                vb[i, 1] += ny * db
                v[i, 0] += nx * dn
                v[i, 1] += ny * dn
            for i in range(n):
                if involved[i]:
                    _pivot(v, jp, i, body[i, 0], body[i, 1], k_a, m_inv, jmax_p)
                    _gear(w, jg, i, cmd_w[i], i_sum, i_inv, jmax_g)
        for c in range(m):  # the normal impulses, for the next sub-step's warm start
            i, j = int(con[c, 1]), int(con[c, 2])
            if con[c, 0] == 0.0:
                jn_o[i, j] = con[c, 8]
            else:
                jn_r[i, j] = con[c, 8]
        clock[0] = t + h


@nb.njit(cache=True, nogil=True, _nrt=False)
def _batch_worlds(k_lo, k_hi, n, st, cmd_v, cmd_w, caps, cap_off, boxes, box_off, bounds, cst, substeps, iterations, event_gap, scratch):  # pragma: no cover
    """Worlds ``k_lo .. k_hi - 1`` of the batch, one period each (the state ``st`` unpacked once
    per run of worlds, not per world)."""
    p, a, v, w, jp, jg, touch_o, last_o, jn_o, touch_r, last_r, jn_r, clock, ev_o, ev_r, vb = st
    for k in range(k_lo, k_hi):
        r0, r1 = k * n, (k + 1) * n
        cp = caps[cap_off[k] : cap_off[k + 1]]
        bx = boxes[box_off[k] : box_off[k + 1]]
        ns = cp.shape[0] + bx.shape[0] + 4
        _world_period(n, p[r0:r1], a[r0:r1], v[r0:r1], w[r0:r1], jp[r0:r1], jg[r0:r1], cmd_v[r0:r1], cmd_w[r0:r1], cp, bx, bounds[k],
                      touch_o[r0:r1, :ns], last_o[r0:r1, :ns], jn_o[r0:r1, :ns], touch_r[r0:r1], last_r[r0:r1], jn_r[r0:r1], clock[k : k + 1],
                      ev_o[r0:r1], ev_r[r0:r1], vb[r0:r1], cst, substeps, iterations, event_gap, scratch)


@nb.njit(cache=True, nogil=True)
def _step_serial(n, st, cmd_v, cmd_w, caps, cap_off, boxes, box_off, bounds, cst, substeps, iterations, event_gap, blocks):  # pragma: no cover
    scratch = _scratch(n, st[6].shape[1])
    _batch_worlds(0, cap_off.shape[0] - 1, n, st, cmd_v, cmd_w, caps, cap_off, boxes, box_off, bounds, cst, substeps, iterations, event_gap, scratch)


@nb.njit(cache=True, nogil=True, parallel=True)
def _step_parallel(n, st, cmd_v, cmd_w, caps, cap_off, boxes, box_off, bounds, cst, substeps, iterations, event_gap, blocks):  # pragma: no cover
    """:func:`_step_serial` on numba's threads: ``prange`` over ``blocks`` blocks of consecutive
    worlds, each block's work arrays allocated once."""
    b_count = cap_off.shape[0] - 1
    blocks = max(1, min(b_count, blocks))
    for q in nb.prange(blocks):
        scratch = _scratch(n, st[6].shape[1])
        _batch_worlds(q * b_count // blocks, (q + 1) * b_count // blocks, n, st, cmd_v, cmd_w, caps, cap_off, boxes, box_off, bounds, cst, substeps,
                      iterations, event_gap, scratch)


@nb.njit(cache=True)
def _contact(touch_o, touch_r, b_count, n):  # pragma: no cover - compiled
    """``(B, N)``: robot i of world b touches a static shape (a row of ``touch_o`` ``(B * N, S)``)
    or a teammate (its row or its column of world b's block of ``touch_r`` ``(B * N, N)``)."""
    out = np.zeros((b_count, n), np.bool_)
    for b in range(b_count):
        r0 = b * n
        for i in range(n):
            hit = False
            for j in range(touch_o.shape[1]):
                hit = hit or touch_o[r0 + i, j]
            for j in range(n):
                hit = hit or touch_r[r0 + i, j] or touch_r[r0 + j, i]
            out[b, i] = hit
    return out


def _empty_state(worlds: int, n: int, shapes: int) -> list[np.ndarray]:
    """Zeroed state of ``worlds`` worlds of ``n`` robots (``worlds * n`` rows), room for
    ``shapes`` static shapes per world (the order of ``_STATE``)."""
    m = worlds * n
    return [np.zeros((m, 2)), np.zeros(m), np.zeros((m, 2)), np.zeros(m), np.zeros((m, 2)), np.zeros(m),
            np.zeros((m, shapes), np.bool_), np.full((m, shapes), -np.inf), np.zeros((m, shapes)),
            np.zeros((m, n), np.bool_), np.full((m, n), -np.inf), np.zeros((m, n)), np.zeros(worlds),
            np.zeros(m, np.int64), np.zeros(m, np.int64), np.zeros((m, 2))]


class KinematicWorld:
    """:class:`deform_env.physics.World`'s model computed in numba (see the module docstring).

    :class:`~deform_env.physics.World`'s constructor (without ``compiled``) and the part of its
    interface the envs use (``step``, ``pose``, ``positions``, ``headings``, ``in_contact``,
    ``touching``, ``time``, the event counters, ``bind_clock``, ``bind_events``; no pymunk
    ``space`` or ``bodies``), so an env takes either; :class:`KinematicBatch` steps many of
    them in one call (a world in a batch reads and writes the batch's rows: do not rebind its
    clock or events then).

    Args:
        obstacles: scenario obstacles (``Wall``/``Box``/``Cylinder``).
        bounds: ``((xmin, ymin), (xmax, ymax))``.
        positions: ``(N, 2)`` start positions, m.
        headings: ``(N,)`` start headings, rad.
        robot: robot model.
        config: integration settings.
    """

    #: Chipmunk solver rounds per sub-step (World's ``space.iterations``)
    iterations = 20

    def __init__(self, obstacles: list, bounds: np.ndarray, positions: np.ndarray, headings: np.ndarray,
                 robot: RobotConfig = RobotConfig(), config: PhysicsConfig = PhysicsConfig()) -> None:
        self.robot, self.config = robot, config
        self.obstacles = ObstacleSet.from_obstacles(list(obstacles), np.asarray(bounds, float).reshape(2, 2))
        n = self.num_robots = len(positions)
        self.num_shapes = len(self.obstacles.capsules) + len(self.obstacles.boxes) + 4
        self.constants = constants(robot, config)
        self._work = _scratch(n, self.num_shapes)  # the kernel's work arrays
        st = _empty_state(1, n, self.num_shapes)
        st[0][:] = np.asarray(positions, np.float64).reshape(n, 2)
        st[1][:] = np.asarray(headings, np.float64).reshape(n)
        self._bind(st)

    def _bind(self, st: list[np.ndarray]) -> None:
        self._st = st
        self._clock = st[12]
        self.obstacle_events, self.robot_events = st[13], st[14]

    @property
    def time(self) -> float:
        """Simulated time since the world was built, s."""
        return float(self._clock[0])

    @property
    def positions(self) -> np.ndarray:
        """``(N, 2)`` robot positions, m."""
        return self._st[0].copy()

    @property
    def headings(self) -> np.ndarray:
        """``(N,)`` headings wrapped to [-pi, pi), rad."""
        return (self._st[1] + np.pi) % (2 * np.pi) - np.pi

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (N, 2) m, headings (N,) rad wrapped to [-pi, pi))``."""
        return self.positions, self.headings

    def in_contact(self) -> tuple[np.ndarray, np.ndarray]:
        """Per robot: touching an obstacle now, touching a teammate now."""
        tr = self._st[9]
        return self._st[6].any(axis=1), tr.any(axis=1) | tr.any(axis=0)

    @property
    def touching(self) -> bool:
        """Whether some robot touches something now."""
        return bool(self._st[6].any() or self._st[9].any())

    def bind_clock(self, buffer: np.ndarray) -> None:
        """Keep the simulated time in ``buffer`` (a ``(1,)`` float64 view), from the current time."""
        buffer[0] = self._clock[0]
        self._st[12] = self._clock = buffer

    def bind_events(self, obstacle: np.ndarray, robot: np.ndarray) -> None:
        """Count the collision events into ``obstacle`` and ``robot`` (``(N,)`` int64 views)."""
        obstacle[:], robot[:] = self.obstacle_events, self.robot_events
        self._st[13], self._st[14] = obstacle, robot
        self.obstacle_events, self.robot_events = obstacle, robot

    def begin_period(self) -> None:
        """Zero the period's collision event counters."""
        self.obstacle_events[:] = 0
        self.robot_events[:] = 0

    def step(self, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drive every robot with its unicycle command for one control period.

        Args:
            v: ``(N,)`` forward speeds, m/s.
            w: ``(N,)`` turn rates, rad/s.

        Returns:
            ``(obstacle_events, robot_events)``: ``(N,)`` new collision events this period.
        """
        n = self.num_robots
        if np.shape(v) != (n,) or np.shape(w) != (n,):
            raise ValueError(f"step: v and w must have shape ({n},), got {np.shape(v)} and {np.shape(w)}")
        st, o = self._st, self.obstacles
        _world_period(self.num_robots, *st[:6], np.ascontiguousarray(v, np.float64), np.ascontiguousarray(w, np.float64), o.capsules, o.boxes,
                      o.bounds, *st[6:12], st[12], st[13], st[14], st[15], self.constants, self.config.substeps, self.iterations, self.config.event_gap,
                      self._work)
        return self.obstacle_events.copy(), self.robot_events.copy()


class KinematicBatch:
    """The state of B kinematic worlds of N robots in shared arrays, stepped in one call.

    A world joins with :meth:`bind` (after its env's reset): its state is copied into its rows
    and the world then reads and writes those rows, so its own methods stay valid.

    Args:
        worlds: B.
        num_robots: N.
        clocks: ``(B,)`` float64 the worlds' clocks; events: ``(obstacle, robot)`` ``(B, N)``
            int64 the event counters (the vector env's arrays; the batch writes into them).
    """

    def __init__(self, worlds: int, num_robots: int, clocks: np.ndarray, events: tuple[np.ndarray, np.ndarray]) -> None:
        self.num_worlds, self.num_robots = int(worlds), int(num_robots)
        b, n = self.num_worlds, self.num_robots
        if clocks.shape != (b,) or clocks.dtype != np.float64:
            raise ValueError(f"clocks must be a ({b},) float64 array, got {clocks.shape} {clocks.dtype}")
        for e in events:  # the kernel writes through views of these: they must be C-contiguous
            if e.shape != (b, n) or e.dtype != np.int64 or not e.flags.c_contiguous:
                raise ValueError(f"events must be two C-contiguous ({b}, {n}) int64 arrays, got {e.shape} {e.dtype}")
        self._clocks, self._events = clocks, events
        self._shapes = 0
        self.worlds: list[KinematicWorld | None] = [None] * self.num_worlds
        self._unbound = self.num_worlds  # worlds not bound yet (a step refuses them)
        self._alloc(8)

    def _alloc(self, shapes: int) -> None:
        st = _empty_state(self.num_worlds, self.num_robots, shapes)
        st[12] = self._clocks
        st[13], st[14] = self._events[0].reshape(-1), self._events[1].reshape(-1)
        if self._shapes:  # carry the bound worlds over
            old = self.state
            for i in (0, 1, 2, 3, 4, 5, 9, 10, 11, 15):
                st[i][...] = old[i]
            for i in (6, 7, 8):
                st[i][:, : self._shapes] = old[i]
        self.state, self._shapes = st, shapes
        for k, x in enumerate(self.worlds):
            if x is not None:
                x._bind(self._views(k, x.num_shapes))

    def _views(self, k: int, shapes: int) -> list[np.ndarray]:
        n, st = self.num_robots, self.state
        r = slice(k * n, (k + 1) * n)
        return [st[0][r], st[1][r], st[2][r], st[3][r], st[4][r], st[5][r], st[6][r, :shapes], st[7][r, :shapes], st[8][r, :shapes],
                st[9][r], st[10][r], st[11][r], st[12][k : k + 1], st[13][r], st[14][r], st[15][r]]

    def bind(self, k: int, world: KinematicWorld) -> None:
        """World ``k`` (a fresh :class:`KinematicWorld`) joins the batch: its state into row k."""
        if world.num_robots != self.num_robots:
            raise ValueError(f"bind: the world has {world.num_robots} robots, the batch {self.num_robots}")
        ref = next((x for x in self.worlds if x is not None), None)
        if ref is not None and not np.array_equal(ref.constants, world.constants):
            raise ValueError("bind: the world's robot model or physics settings differ from the batch's other worlds")
        if world.num_shapes > self._shapes:
            self._alloc(max(world.num_shapes, 2 * self._shapes))
        views = self._views(k, world.num_shapes)
        for a, b in zip(views, world._st):
            a[...] = b
        self.state[6][k * self.num_robots : (k + 1) * self.num_robots, world.num_shapes :] = False
        world._bind(views)
        self._unbound -= self.worlds[k] is None
        self.worlds[k] = world

    def step(self, v: np.ndarray, w: np.ndarray, statics: tuple, parallel: bool = False) -> None:
        """One control period of every world.

        Args:
            v, w: ``(B * N,)`` commands, world by world (m/s, rad/s).
            statics: ``(capsules, cap_off, boxes, box_off, bounds)`` the worlds' solids end to
                end (world k's rows ``off[k]:off[k + 1]``; ``bounds`` ``(B, 2, 2)``), as the
                vector env packs them for its kernels.
            parallel: share the worlds among numba's threads (each computed as alone).
        """
        m = self.num_worlds * self.num_robots
        if self._unbound:
            raise RuntimeError(f"step: worlds {[k for k, x in enumerate(self.worlds) if x is None]} are not bound (bind each after its reset)")
        if np.shape(v) != (m,) or np.shape(w) != (m,):
            raise ValueError(f"step: v and w must have shape ({m},), got {np.shape(v)} and {np.shape(w)}")
        x0 = self.worlds[0]
        run = _step_parallel if parallel and self.num_worlds > 1 else _step_serial
        run(self.num_robots, tuple(self.state), np.ascontiguousarray(v, np.float64), np.ascontiguousarray(w, np.float64), *statics,
            x0.constants, x0.config.substeps, x0.iterations, x0.config.event_gap, 8 * nb.get_num_threads())

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (B * N, 2) m, headings (B * N,) rad wrapped to [-pi, pi))``."""
        return self.state[0].copy(), (self.state[1] + np.pi) % (2 * np.pi) - np.pi

    def contact(self) -> np.ndarray:
        """``(B, N)`` whether each robot touches an obstacle or a teammate now."""
        return _contact(self.state[6], self.state[9], self.num_worlds, self.num_robots)
