"""The env's control step as a few compiled calls, for one world or many.

The env's Python layer (:mod:`deform_env.env`) and the batched one (:mod:`deform_env.vector`)
call these kernels once per control step instead of a few dozen numpy calls.  Each kernel is a
composition of the compiled pieces the modules already have (the ray cast of
:mod:`.sensors`, the observation packing of :mod:`.observations`, the clearance queries of
:mod:`.geometry`, the path projection of :mod:`.guidance`, the label-free shape errors of
:mod:`.label_free`), so every value is computed by the same floating-point operations in the
same order as before, bit for bit:

=========================  ======================================================================
kernel                     what it does (shapes for N robots, L + D rays, F formations)
=========================  ======================================================================
:func:`sense`              velocities ``(N, 2)`` (v m/s, w rad/s) measured over the period, the
                           arc lengths ``(N,)`` on the guidance path (windowed projection), the
                           look-ahead points ``(N, 2)`` and the raw ranges ``(N, L + D)`` (m)
:func:`observe`            observations ``(N, size)`` float32 and the clipped counts ``(N,)``,
                           the gaps to obstacles and teammates ``(N,)`` (m), the goal distances
                           ``(N,)`` (m), the team's mean heading (rad) and the label-free errors
                           (m) of the candidate formations
:func:`rewards`            the five reward terms ``(5, N)`` and their sums ``(N,)``
:func:`outcome`            a step's events per robot, arrival of the team, any collision
:func:`record`             the per-step episode bookkeeping (path lengths, effort integrals,
                           arrivals, closest pair, the event and clipping counters)
:func:`finish_many`        the closest shape's error, rewards, returns and episode ends of B
                           worlds without the episode metrics
:func:`oracle_path`,       the oracle formation target of the episode metrics (the tangent between
:func:`oracle_fit`         them is numpy's ``arctan2``, which differs from the C library's);
:func:`sample_targets`     with the nominal target, the geometry of a sample in one call
:func:`sense_closest`      :func:`sense` and the closest library shape
                           (:func:`deform_env.formations.closest_label_free`) as one piece of work
                           per numba thread (the search and some robots' rays, the others' rays);
                           :func:`closest_lead` balances the pieces
:func:`sense_observe_many` :func:`sense` then :func:`observe` for B worlds in one call
                           (worlds packed end to end, see :class:`deform_env.vector.VectorFormationEnv`);
                           ``sense_observe_many_parallel`` shares the worlds among numba's threads
=========================  ======================================================================

Means over robots use :func:`pairwise_sum`, numpy's own summation order, so a mean taken here
equals ``np.mean`` of the same values exactly (numpy sums 8 interleaved partial sums for 8 or
more values, which a plain loop does not reproduce).

The per-world pieces of the batched kernels (:func:`_worlds` and what it calls, the ray cast
:func:`deform_env.geometry._cast_shared_into`, the kinematic period
:func:`deform_env.kinematic._world_period`) are compiled with ``_nrt=False``, without numba's
reference counts: they allocate nothing and return no arrays, their callers own every array
they are given, so the views they take of them need no counts.  The counts' atomic increments
and decrements, a call each per view, were about a quarter of the compiled time of a batched
step with VMAS's sensing (a sampling profile at B = 1 024, no committed rows); the values are
the same bit for bit.  numba holds such a function to that: an allocation in it, or in a
function it calls (compiled with its flags), fails to compile; a function inlined into it
(``inline="always"``) takes its flags and needs none of its own.  ``tests/test_kernels.py``
checks that no step leaks or keeps numba's arrays (the count of numba's live allocations).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numba as nb
import numpy as np

from .geometry import _cast, _clearances, _clearances_into
from .guidance import _point_at, _point_at_into, _project, _project_into
from .label_free import _closest_label_free, _label_free_errors_into, _label_free_errors_of, errors_work, mean_heading
from .observations import _build, _build_into
from .sensors import _scan, _scan_rows, _scan_rows_into, scan_work

__all__ = ["pairwise_sum", "sense", "sense_closest", "observe", "rewards", "least_two", "outcome", "record", "sense_observe_many", "sense_observe_many_parallel",
           "finish_many", "oracle_path", "oracle_fit", "sample_targets", "numba_threads", "check_threads", "closest_lead"]

#: the centre distance below which a pair counts as closer than d_safe, m (Table I)
D_SAFE = 0.3
#: the start-up time excluded from ``min_pair_distance_settled``, s
SETTLE_S = 2.0


def check_threads(threads: int | None) -> int | None:
    """``threads`` as an int (None stays None: every thread), or a ValueError naming the range."""
    if threads is not None and not 1 <= int(threads) <= nb.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads must be between 1 and {nb.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS), got {threads}")
    return None if threads is None else int(threads)


@contextmanager
def numba_threads(threads: int | None) -> Iterator[None]:
    """numba's thread count (of the calling thread) set to ``threads`` (None: every thread) for
    the block, with numba's parallel chunk size 1 (a schedule entry per iteration).  The OpenMP
    layer still gives each thread one contiguous block of the entries (measured with numba 0.68),
    so a kernel whose iterations cost unevenly cuts its work itself (:func:`sense_closest`)."""
    prev = nb.get_num_threads()
    want = threads or nb.config.NUMBA_NUM_THREADS
    chunk = nb.get_parallel_chunksize()
    if prev != want:  # each call costs a few us: set only what differs
        nb.set_num_threads(want)
    if chunk != 1:  # a schedule entry per iteration
        nb.set_parallel_chunksize(1)
    try:
        yield
    finally:
        if chunk != 1:
            nb.set_parallel_chunksize(chunk)
        if prev != want:
            nb.set_num_threads(prev)


@nb.njit(cache=True)
def pairwise_sum(a):  # pragma: no cover - compiled
    """Sum of a 1-D float64 array in numpy's order (``np.add.reduce``'s pairwise summation)."""
    n = a.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return res
    if n <= 128:
        r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
        i = 8
        stop = n - (n % 8)
        while i < stop:
            r0 += a[i]
            r1 += a[i + 1]
            r2 += a[i + 2]
            r3 += a[i + 3]
            r4 += a[i + 4]
            r5 += a[i + 5]
            r6 += a[i + 6]
            r7 += a[i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return pairwise_sum(a[:n2]) + pairwise_sum(a[n2:])


@nb.njit(cache=True)
def _velocities(p0, h0, p1, h1, dt):  # pragma: no cover - compiled
    """``(N, 2)`` each robot's forward speed (m/s, along its mean heading) and turn rate (rad/s) over the period."""
    vel = np.empty((p1.shape[0], 2))
    _velocities_into(p0, h0, p1, h1, dt, vel)
    return vel


@nb.njit(cache=True, _nrt=False)
def _velocities_into(p0, h0, p1, h1, dt, vel):  # pragma: no cover - compiled
    """:func:`_velocities` into ``vel (N, 2)``."""
    n = p1.shape[0]
    for i in range(n):
        dh = (h1[i] - h0[i] + np.pi) % (2 * np.pi) - np.pi
        mid = h0[i] + 0.5 * dh
        dx, dy = p1[i, 0] - p0[i, 0], p1[i, 1] - p0[i, 1]
        vel[i, 0] = (dx * np.cos(mid) + dy * np.sin(mid)) / dt
        vel[i, 1] = dh / dt


@nb.njit(cache=True)
def sense(p0, h0, p1, h1, dt, s_old, path_pts, path_s, back, ahead, lookahead, offsets, rot, segs, discs, radius, rmax, n_lidar, limits, no_return):  # pragma: no cover
    """Velocities, path arc lengths, look-ahead points and raw ranges after a step.

    Args:
        p0, h0: ``(N, 2)``, ``(N,)`` poses before the step (m, rad); p1, h1: after it.
        dt: control period, s.
        s_old: ``(N,)`` arc lengths before the step (the projection window's centre), m.
        path_pts, path_s: the guidance polyline's table ``(K, 6)``
            (:attr:`deform_env.guidance.GuidancePath.table`) and its arc lengths ``(K,)``.
        back, ahead: the projection window, m; lookahead: the look-ahead distance, m.
        offsets: ``(L + D,)`` ray offsets from the heading, rad (empty: no sensor).
        rot: ``(L + D, 2)`` their cosines and sines for rotated ray directions, or ``(0, 2)``
            for the exact ones (:attr:`deform_env.sensors.SensorSuite.rotation`).
        segs, discs: the ray-cast primitives of the world (:class:`~deform_env.geometry.ObstacleSet`).
        radius: robot radius, m; rmax: the longest sensor range, m; n_lidar: L.
        limits: ``(4,)`` lidar min/max and depth min/max range, m; no_return: the camera's
            teammate rule.

    Returns:
        ``(vel (N, 2), s (N,), look (N, 2), ranges (N, L + D))``.
    """
    vel = _velocities(p0, h0, p1, h1, dt)
    s = _project(p1, path_pts, path_s, s_old, back, ahead)
    look = _point_at(s + lookahead, path_pts, path_s)
    if offsets.shape[0] > 0:
        ranges = _scan(p1, h1, offsets, rot, segs, discs, radius, rmax, n_lidar, limits[0], limits[1], limits[2], limits[3], no_return)
    else:
        ranges = np.zeros((p1.shape[0], 0))
    return vel, s, look, ranges


@nb.njit(cache=True, parallel=True)
def sense_closest(p0, h0, p1, h1, dt, s_old, path_pts, path_s, back, ahead, lookahead, offsets, rot, segs, discs, radius, rmax, n_lidar, limits,
                  no_return, slots, sorted_slots, cand, first, duals, cols, tasks, lead):  # pragma: no cover - compiled
    """:func:`sense` and the closest library shape after a step, shared among numba's threads
    (the two need only the new poses; a single env with ``threads`` > 1 uses it).

    The work is cut into ``tasks`` pieces, one per thread: piece 0 is the closest-shape search
    and the rays of robots ``0 .. lead - 1``; pieces 1 .. ``tasks`` - 1 share the other robots'
    rays evenly.  numba's OpenMP layer gives each thread one contiguous block of a parallel
    loop's iterations whatever the chunk size (measured with numba 0.68), so a thread does not
    take a task another has left: the caller balances the pieces with ``lead``
    (:func:`closest_lead`).  How the work is cut changes no value.

    Args:
        p0 ... no_return: as :func:`sense`.
        slots: ``(F, N, 2)`` the library's slot offsets; cand, first, duals, cols: the search's
            candidates, first shape and warm start (:meth:`deform_env.episode.ShapeObserver.search`;
            the warm start is updated in place).
        tasks: pieces (1 or more; 1: the search then every ray, on one thread).
        lead: robots (0 to N) whose rays piece 0 casts after the search.

    Returns:
        ``(vel (N, 2), s (N,), look (N, 2), ranges (N, L + D), j, error)``: :func:`sense`'s
        values and :func:`deform_env.formations.closest_label_free`'s at the team's mean heading,
        each robot's readings and the search computed as alone, so the same bit for bit.
    """
    n = p1.shape[0]
    vel = _velocities(p0, h0, p1, h1, dt)
    s = _project(p1, path_pts, path_s, s_old, back, ahead)
    look = _point_at(s + lookahead, path_pts, path_s)
    ranges = np.empty((n, offsets.shape[0]))
    rays = offsets.shape[0] > 0
    k = max(tasks, 1)
    m = min(max(lead, 0), n) if k > 1 else n
    best = np.empty(2)
    for t in nb.prange(k):
        if t == 0:
            j, err = _closest_label_free(p1, slots, sorted_slots, cand, mean_heading(h1), first, duals, cols)
            best[0] = j
            best[1] = err
            lo, hi = 0, m
        else:
            lo, hi = m + (t - 1) * (n - m) // (k - 1), m + t * (n - m) // (k - 1)
        if rays and hi > lo:
            _scan_rows(p1, h1, offsets, rot, segs, discs, radius, rmax, n_lidar, limits[0], limits[1], limits[2], limits[3], no_return, lo, hi, ranges)
    return vel, s, look, ranges, int(best[0]), best[1]


def closest_lead(num_robots: int, candidates: int, tasks: int) -> int:
    """``lead`` of :func:`sense_closest`: the robots whose rays the search's thread casts too,
    so that the ``tasks`` pieces take about as long.

    The search's cost relative to the whole ray cast, ``q``, as measured on two cores at N = 50
    with both sensors: about 0.45 on a step that evaluates at most three candidate shapes, 1.4
    on one that evaluates more than 8 (a large library's full scan, every 10 steps), and almost
    nothing in between (a small library, scanned in full every step).  Piece 0 then takes the share ``(1 - q (tasks - 1)) / tasks`` of the robots (none
    when negative).  A poor guess costs time only, never a value.
    """
    if tasks <= 1:
        return num_robots
    q = 0.45 if candidates <= 3 else (1.4 if candidates > 8 else 0.05)
    return int(max(0.0, (1.0 - q * (tasks - 1)) / tasks) * num_robots)


@nb.njit(cache=True)
def observe(p, h, vel, look, goal, lidar, depth, lo, hi, caps, boxes, bounds, radius, slots, cand):  # pragma: no cover
    """Observations and the facts of the observation step.

    Args:
        p, h, vel, look: ``(N, 2)``, ``(N,)``, ``(N, 2)``, ``(N, 2)``; goal: ``(2,)``.
        lidar, depth: ``(N, L)``, ``(N, D)`` ranges, m (zero columns when a sensor is off).
        lo, hi: the observation bounds ``(size,)``.
        caps, boxes, bounds: the obstacle solids and the bounds rectangle.
        radius: robot radius, m.
        slots: ``(F, N, 2)`` the library's slot offsets; cand: indices of the formations whose
            error is wanted.

    Returns:
        ``(obs (N, size) float32, clipped (N,), clearance (N,), robot_clearance (N,),
        goal_dist (N,), heading, errors (len(cand),))``.
    """
    obs, clipped = _build(p, h, vel, look, goal, lidar, depth, lo, hi)
    clear, clear_r = _clearances(p, caps, boxes, bounds, radius)
    n = p.shape[0]
    gd = np.empty(n)
    for i in range(n):
        dx, dy = p[i, 0] - goal[0], p[i, 1] - goal[1]
        gd[i] = np.sqrt(dx * dx + dy * dy)
    heading = mean_heading(h)
    errors = _label_free_errors_of(p, slots, cand, heading)
    return obs, clipped, clear, clear_r, gd, heading, errors


@nb.njit(cache=True)
def least_two(a, b):  # pragma: no cover - compiled
    """``(a.min(), b.min())`` of two non-empty arrays in one call (as numpy computes them)."""
    return a.min(), b.min()


@nb.njit(cache=True)
def rewards(w, progress, formation_error, events, reached, per_robot):  # pragma: no cover
    """The reward terms of :func:`deform_env.rewards.compute_rewards`, compiled.

    Args:
        w: ``(5,)`` weights: progress, formation, collision, goal, time.
        progress: ``(N,)`` arc-length gains, m; formation_error: m; events: ``(N,)`` int.
        reached: the team reached the goal; per_robot: per-robot progress and collision.

    Returns:
        ``(rewards (N,), terms (5, N))`` in the order of :data:`deform_env.rewards.TERMS`.
    """
    n = progress.shape[0]
    terms = np.empty((5, n))
    form = -w[1] * formation_error
    goal = w[3] if reached else 0.0
    time = -w[4]
    if per_robot:
        for i in range(n):
            terms[0, i] = w[0] * progress[i]
            terms[2, i] = -w[2] * float(events[i])
    else:
        prog = w[0] * (pairwise_sum(progress) / n)
        total = 0
        for i in range(n):
            total += events[i]
        coll = -w[2] * float(total)
        for i in range(n):
            terms[0, i] = prog
            terms[2, i] = coll
    out = np.empty(n)
    for i in range(n):
        terms[1, i] = form
        terms[3, i] = goal
        terms[4, i] = time
        out[i] = (((terms[0, i] + form) + terms[2, i]) + goal) + time
    return out, terms


@nb.njit(cache=True)
def outcome(goal_dist, goal_radius, ev_o, ev_r):  # pragma: no cover - compiled
    """``(events (N,), reached, collided)`` of a step: each robot's collision events (obstacle
    plus robot), whether every robot is within ``goal_radius`` (m) of the goal (``goal_dist``
    ``(N,)``, m; NaN is not), and whether any robot had an event."""
    n = goal_dist.shape[0]
    ev = np.empty(n, np.int64)
    reached, collided = True, False
    for i in range(n):
        ev[i] = ev_o[i] + ev_r[i]
        if not goal_dist[i] <= goal_radius:
            reached = False
        if ev[i] != 0:
            collided = True
    return ev, reached, collided


@nb.njit(cache=True)
def record(v, w, p, h, dp, goal_dist, robot_clearance, steps, dt, radius, goal_radius, path_length, effort, last_cmd, has_last, arrival, pair_stats,
           clipped, ev_o, ev_r, clipped_total, events_obstacle, events_robot):  # pragma: no cover
    """One step of :meth:`deform_env.episode.EpisodeLog.record`'s arithmetic, in place.

    Args:
        v, w: ``(N,)`` commands, m/s and rad/s; p, h: the new poses; dp: ``(N, 2)`` displacements, m.
        goal_dist, robot_clearance: ``(N,)``, m; steps: the step count after this step.
        dt: control period, s; radius: robot radius, m; goal_radius: m.
        path_length: ``(N,)``; effort: ``(4,)`` (integral of v^2 + w^2, of |w|, sums of dv^2
            and dw^2); last_cmd: ``(N, 2)`` the previous commands; has_last: whether there are;
            arrival: ``(N,)`` first arrival times, s (NaN before); pair_stats: ``(3,)``
            steps below d_safe, closest pair, closest pair after the settling time (m).
        clipped, ev_o, ev_r: ``(N,)`` this step's clipped action components and collision
            events (obstacle, robot), added to the counters ``clipped_total``,
            ``events_obstacle`` and ``events_robot`` ``(N,)``.

    Returns:
        the pose ``(N, 3)`` (x, y, heading) of the trajectory.
    """
    n = v.shape[0]
    for i in range(n):
        clipped_total[i] += clipped[i]
        events_obstacle[i] += ev_o[i]
        events_robot[i] += ev_r[i]
    tmp = np.empty(n)
    for i in range(n):
        path_length[i] += np.sqrt(dp[i, 0] * dp[i, 0] + dp[i, 1] * dp[i, 1])
        tmp[i] = v[i] * v[i] + w[i] * w[i]
    effort[0] += (pairwise_sum(tmp) / n) * dt
    for i in range(n):
        tmp[i] = abs(w[i])
    effort[1] += (pairwise_sum(tmp) / n) * dt
    if has_last:
        for i in range(n):
            d = (v[i] - last_cmd[i, 0]) / dt
            tmp[i] = d * d
        effort[2] += pairwise_sum(tmp) / n
        for i in range(n):
            d = (w[i] - last_cmd[i, 1]) / dt
            tmp[i] = d * d
        effort[3] += pairwise_sum(tmp) / n
    t = steps * dt
    pair = np.inf
    pose = np.empty((n, 3))
    for i in range(n):
        last_cmd[i, 0], last_cmd[i, 1] = v[i], w[i]
        if np.isnan(arrival[i]) and goal_dist[i] <= goal_radius:
            arrival[i] = t
        if robot_clearance[i] < pair:
            pair = robot_clearance[i]
        pose[i, 0], pose[i, 1], pose[i, 2] = p[i, 0], p[i, 1], h[i]
    pair = pair + 2 * radius
    if pair < D_SAFE:
        pair_stats[0] += 1
    if pair < pair_stats[1]:
        pair_stats[1] = pair
    if t > SETTLE_S + 1e-9 and pair < pair_stats[2]:
        pair_stats[2] = pair
    return pose


@nb.njit(cache=True)
def _most(off):  # pragma: no cover - compiled
    """The most rows a world has in a packed array whose world b owns ``off[b]:off[b + 1]``."""
    most = 0
    for b in range(off.shape[0] - 1):
        most = max(most, off[b + 1] - off[b])
    return most


@nb.njit(cache=True)
def _scratch(n_robots, n_rays, size, seg_off, disc_off):  # pragma: no cover - compiled
    """One thread's work arrays for :func:`_worlds`: a world's ranges ``(N, L + D)``, the
    observation row ``(size,)``, the clearance, the label-free and the ray cast's work arrays
    (:func:`deform_env.sensors.scan_work`, for the most segments and discs a world has)."""
    wf, wi, used = errors_work(n_robots)
    return (np.empty((n_robots, n_rays)), np.empty(size), np.empty(n_robots), wf, wi, used,
            scan_work(n_robots, n_rays, _most(seg_off), _most(disc_off)))


@nb.njit(cache=True, _nrt=False)
def _worlds(b_lo, b_hi, n_robots, outs, scratch, p0, h0, p1, h1, dt, s_old, path_pts, path_s, path_off, back, ahead, lookahead, offsets, rot, segs,
            seg_off, discs, disc_off, caps, cap_off, boxes, box_off, bounds, goal, radius, rmax, n_lidar, limits, no_return, lo, hi, lidar_on, depth_on,
            slots, cand):  # pragma: no cover
    """Worlds ``b_lo .. b_hi - 1`` of :func:`sense_observe_many`, written into ``outs``
    (:func:`sense` and :func:`observe`'s steps, each into the output rows, in the work arrays
    ``scratch`` of :func:`_scratch`).  One call per run of worlds, not per world: a call with
    this many arrays costs about a microsecond, a sixth of a world's work with VMAS's sensing."""
    vel, s, look, rng, obs, clipped, clear, clear_r, gd, heading, errors = outs
    tmp, row, near, wf, wi, used, cast = scratch
    for b in range(b_lo, b_hi):
        r0, r1 = b * n_robots, (b + 1) * n_robots
        pts = path_pts[path_off[b] : path_off[b + 1]]
        ps = path_s[path_off[b] : path_off[b + 1]]
        p1b, h1b = p1[r0:r1], h1[r0:r1]
        vb, sb, lb = vel[r0:r1], s[r0:r1], look[r0:r1]
        _velocities_into(p0[r0:r1], h0[r0:r1], p1b, h1b, dt, vb)
        _project_into(p1b, pts, ps, s_old[r0:r1], back, ahead, sb)
        _point_at_into(sb, lookahead, pts, ps, lb)
        ranges = rng[r0:r1] if rng.shape[0] > 0 else tmp  # the ranges kept, or a world's scratch
        if offsets.shape[0] > 0:
            _scan_rows_into(p1b, h1b, offsets, rot, segs[seg_off[b] : seg_off[b + 1]], discs[disc_off[b] : disc_off[b + 1]], radius, rmax, n_lidar,
                            limits[0], limits[1], limits[2], limits[3], no_return, 0, n_robots, ranges, cast)
        lid = ranges[:, :n_lidar] if lidar_on else ranges[:, :0]
        dep = ranges[:, n_lidar:] if depth_on else ranges[:, :0]
        # :func:`observe`'s steps
        _build_into(p1b, h1b, vb, lb, goal[b], lid, dep, lo, hi, obs[r0:r1], clipped[r0:r1], row)
        _clearances_into(p1b, caps[cap_off[b] : cap_off[b + 1]], boxes[box_off[b] : box_off[b + 1]], bounds[b], radius, clear[r0:r1], clear_r[r0:r1], near)
        for i in range(n_robots):
            dx, dy = p1b[i, 0] - goal[b, 0], p1b[i, 1] - goal[b, 1]
            gd[r0 + i] = np.sqrt(dx * dx + dy * dy)
        hb = mean_heading(h1b)
        heading[b] = hb
        _label_free_errors_into(p1b, slots, cand, hb, errors[b], wf, wi, used)


@nb.njit(cache=True)
def _outputs(m, b_count, n_rays, size, n_forms, keep_ranges):  # pragma: no cover - compiled
    return (np.empty((m, 2)), np.empty(m), np.empty((m, 2)), np.empty((m if keep_ranges else 0, n_rays)), np.empty((m, size), np.float32), np.empty(m, np.int64),
            np.empty(m), np.empty(m), np.empty(m), np.empty(b_count), np.empty((b_count, n_forms)))


@nb.njit(cache=True)
def sense_observe_many(
    p0, h0, p1, h1, dt, s_old, path_pts, path_s, path_off, back, ahead, lookahead, offsets, rot, segs, seg_off, discs, disc_off,
    caps, cap_off, boxes, box_off, bounds, goal, radius, rmax, n_lidar, limits, no_return, lo, hi, lidar_on, depth_on, slots, n_robots,
    keep_ranges,
):  # pragma: no cover
    """:func:`sense` and :func:`observe` (every formation a candidate) for B worlds of N robots.

    The per-robot arrays are the worlds' arrays end to end (``(B * N, ...)``); the per-world
    static arrays likewise, world b's rows being ``off[b]:off[b + 1]`` of each; ``bounds`` is
    ``(B, 2, 2)`` and ``goal`` ``(B, 2)``.  :func:`sense_observe_many_parallel` shares the
    worlds among numba's threads.  Each world's values are computed into the output rows
    directly, in work arrays allocated once per call (per thread), by the same operations as
    :func:`sense` and :func:`observe`: the same values bit for bit.

    ``keep_ranges``: return the raw ranges; else ``ranges`` has no rows and each world's are
    cast into a scratch array (at B = 4 096 with both sensors they would be 18 MB a step).

    Returns:
        ``(vel, s, look, ranges, obs, clipped, clear, clear_r, goal_dist)`` end to end, and
        ``heading (B,)``, ``errors (B, F)``.
    """
    m = p1.shape[0]
    b_count = m // n_robots
    outs = _outputs(m, b_count, offsets.shape[0], lo.shape[0], slots.shape[0], keep_ranges)
    cand = np.arange(slots.shape[0])
    scratch = _scratch(n_robots, offsets.shape[0], lo.shape[0], seg_off, disc_off)
    _worlds(0, b_count, n_robots, outs, scratch, p0, h0, p1, h1, dt, s_old, path_pts, path_s, path_off, back, ahead, lookahead, offsets, rot, segs,
            seg_off, discs, disc_off, caps, cap_off, boxes, box_off, bounds, goal, radius, rmax, n_lidar, limits, no_return, lo, hi, lidar_on, depth_on,
            slots, cand)
    return outs


@nb.njit(cache=True, parallel=True)
def sense_observe_many_parallel(
    p0, h0, p1, h1, dt, s_old, path_pts, path_s, path_off, back, ahead, lookahead, offsets, rot, segs, seg_off, discs, disc_off,
    caps, cap_off, boxes, box_off, bounds, goal, radius, rmax, n_lidar, limits, no_return, lo, hi, lidar_on, depth_on, slots, n_robots,
    keep_ranges, blocks,
):  # pragma: no cover
    """:func:`sense_observe_many` with the worlds on numba's threads: ``prange`` over ``blocks``
    blocks of consecutive worlds (a few per thread), each block's work arrays allocated once."""
    m = p1.shape[0]
    b_count = m // n_robots
    outs = _outputs(m, b_count, offsets.shape[0], lo.shape[0], slots.shape[0], keep_ranges)
    cand = np.arange(slots.shape[0])
    blocks = max(1, min(b_count, blocks))
    for k in nb.prange(blocks):
        scratch = _scratch(n_robots, offsets.shape[0], lo.shape[0], seg_off, disc_off)
        _worlds(k * b_count // blocks, (k + 1) * b_count // blocks, n_robots, outs, scratch, p0, h0, p1, h1, dt, s_old, path_pts, path_s, path_off,
                back, ahead, lookahead, offsets, rot, segs, seg_off, discs, disc_off, caps, cap_off, boxes, box_off, bounds, goal, radius, rmax, n_lidar,
                limits, no_return, lo, hi, lidar_on, depth_on, slots, cand)
    return outs


@nb.njit(cache=True)
def oracle_path(p, path_pts, path_s):  # pragma: no cover - compiled
    """The oracle target's path geometry at the team's centroid.

    Args:
        p: ``(N, 2)`` positions, m; path_pts, path_s: the guidance polyline's table ``(K, 6)``
            (:attr:`deform_env.guidance.GuidancePath.table`) and its arc lengths.

    Returns:
        ``(centroid (2,), a (2,), b (2,), q (2,))``: the path points 0.2 m behind and ahead of
        the centroid's closest path point q (the tangent is ``b - a``).
    """
    n = p.shape[0]
    sx, sy = 0.0, 0.0
    for i in range(n):  # numpy's order for a mean over the first axis
        sx += p[i, 0]
        sy += p[i, 1]
    c = np.empty((1, 2))
    c[0, 0], c[0, 1] = sx / n, sy / n
    s = _project(c, path_pts, path_s, np.zeros(1), np.inf, np.inf)[0]
    q = np.empty(3)
    q[0], q[1], q[2] = max(0.0, s - 0.2), min(path_s[-1], s + 0.2), s
    pts = _point_at(q, path_pts, path_s)
    return c[0], pts[0], pts[1], pts[2]


@nb.njit(cache=True)
def sample_targets(h, nominal_slots, p, path_pts, path_s):  # pragma: no cover - compiled
    """The geometry of an episode-metrics sample (:meth:`deform_env.episode.EpisodeLog.record`)
    in one call: the team's mean heading, the nominal target and :func:`oracle_path`.

    Args:
        h: ``(N,)`` headings, rad; nominal_slots: ``(N, 2)`` the starting formation's slots, m;
            p: ``(N, 2)`` positions, m; path_pts, path_s: the guidance polyline's table and arc
            lengths (as :func:`oracle_path`).

    Returns:
        ``(heading (rad), nominal (N, 2), centroid, a, b, q)``: the slots turned by the mean
        heading (``cos h x - sin h y``, ``sin h x + cos h y``, the products and differences of
        :func:`deform_env.geometry.rotate`, whose ``cos`` and ``sin`` are the C library's as
        numba's are; tests/test_metrics.py checks both against each other), then
        :func:`oracle_path`'s four points.
    """
    heading = mean_heading(h)
    c, s = np.cos(heading), np.sin(heading)
    n = nominal_slots.shape[0]
    nominal = np.empty((n, 2))
    for i in range(n):
        x, y = nominal_slots[i, 0], nominal_slots[i, 1]
        nominal[i, 0] = c * x - s * y
        nominal[i, 1] = s * x + c * y
    cen, a, b, q = oracle_path(p, path_pts, path_s)
    return heading, nominal, cen, a, b, q


@nb.njit(cache=True)
def oracle_fit(p, c, q, tangent, segs, discs, widths, clearance, slots):  # pragma: no cover - compiled
    """The oracle formation and its placement: the free width across the path at ``q`` (two rays
    of 20 m at ``tangent +- pi / 2``), the widest library shape that fits it, turned to the
    tangent and centred on the centroid ``c``.

    Args:
        p: ``(N, 2)`` positions; c, q: ``(2,)``; tangent: rad; segs, discs: the ray-cast
            primitives; widths: ``(F,)`` the library's widths (widest first), m;
            clearance: the margin the width must leave, m; slots: ``(F, N, 2)``.

    Returns:
        ``(index of the shape, placed slots (N, 2), squared distances robot x slot (N, N))``.
    """
    ang = np.empty((1, 2))
    ang[0, 0], ang[0, 1] = tangent + np.pi / 2, tangent - np.pi / 2
    hits, _ = _cast(q.reshape(1, 2), ang, segs, discs, np.zeros((0, 3)), np.full(1, -1, np.int64), 20.0)
    width = min(hits[0, 0], 20.0) + min(hits[0, 1], 20.0)
    k = widths.shape[0] - 1
    for f in range(widths.shape[0]):
        if widths[f] + clearance <= width:
            k = f
            break
    n = p.shape[0]
    co, si = np.cos(tangent), np.sin(tangent)
    rot = np.empty((n, 2))
    mx, my = 0.0, 0.0
    for j in range(n):
        x, y = slots[k, j, 0], slots[k, j, 1]
        rot[j, 0], rot[j, 1] = co * x - si * y, si * x + co * y
        mx += rot[j, 0]
        my += rot[j, 1]
    mx, my = mx / n, my / n
    cent = np.empty((n, 2))
    for j in range(n):
        cent[j, 0], cent[j, 1] = (rot[j, 0] - mx) + c[0], (rot[j, 1] - my) + c[1]
    cost = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            dx, dy = p[i, 0] - cent[j, 0], p[i, 1] - cent[j, 1]
            cost[i, j] = dx * dx + dy * dy
    return k, cent, cost


@nb.njit(cache=True)
def finish_many(w, per_robot, s_old, s, goal_dist, errors, closest, steps, ev_o, ev_r, books, goal_radius, stop_on_collision, max_cycles,
                returns):  # pragma: no cover
    """The rest of a step of B worlds of N robots without the episode metrics: the closest
    library shape's error (as :class:`deform_env.episode.ShapeObserver` picks it), the rewards
    (:func:`rewards`), the returns and the episode ends.

    Args:
        w: ``(5,)`` reward weights; per_robot: the reward mode.
        s_old, s: ``(B * N,)`` arc lengths before and after the step, m; goal_dist: ``(B * N,)``, m.
        errors: ``(B, F)`` every library shape's label-free error, m.
        closest: ``(B,)`` each world's last closest shape (-1: none), updated.
        steps: ``(B,)`` each world's step count before this step, incremented.
        ev_o, ev_r: ``(B, N)`` the step's collision events with obstacles and with teammates;
            books: ``(B, 2)`` each world's events so far (obstacle, robot), added to.
        goal_radius: m.
        stop_on_collision: terminate at the first collision; max_cycles: ``(B,)`` episode lengths.
        returns: ``(B, N)`` the episode returns so far, updated.

    Returns:
        ``(rewards (B, N), terms (B, 5, N), formation_error (B,), terminated (B,), truncated (B,))``.
    """
    b_count, n = returns.shape
    f_count = errors.shape[1]
    rew = np.empty((b_count, n))
    terms = np.empty((b_count, 5, n))
    err = np.empty(b_count)
    terminated = np.zeros(b_count, np.bool_)
    truncated = np.zeros(b_count, np.bool_)
    events = np.empty(n, np.int64)
    for b in range(b_count):
        steps[b] += 1
        last = closest[b]
        if f_count <= 8 or last < 0 or steps[b] % 10 == 0:
            j0, j1 = 0, f_count
        else:
            j0, j1 = max(last - 1, 0), min(last + 2, f_count)
        k = j0
        for j in range(j0 + 1, j1):  # np.argmin: the first minimum, a NaN first of all
            if np.isnan(errors[b, k]):
                break
            if errors[b, j] < errors[b, k] or np.isnan(errors[b, j]):
                k = j
        closest[b] = k
        err[b] = errors[b, k]
        r0, r1 = b * n, (b + 1) * n
        reached = True
        total = 0
        for i in range(n):
            if not goal_dist[r0 + i] <= goal_radius:
                reached = False
            events[i] = ev_o[b, i] + ev_r[b, i]
            total += events[i]
            books[b, 0] += ev_o[b, i]
            books[b, 1] += ev_r[b, i]
        rb, tb = rewards(w, s[r0:r1] - s_old[r0:r1], err[b], events, reached, per_robot)
        for i in range(n):
            rew[b, i] = rb[i]
            returns[b, i] += rb[i]
        terms[b] = tb
        terminated[b] = reached or (stop_on_collision and total > 0)
        truncated[b] = (not terminated[b]) and steps[b] >= max_cycles[b]
    return rew, terms, err, terminated, truncated
