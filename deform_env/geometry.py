"""Static obstacle geometry as numpy arrays: signed distances, ray casts, occupancy grids.

Every obstacle of a scenario is one of three solids (the kinds of the paper's world file):

* ``wall``     — a capsule: the segment ``a``–``b`` swept by a disc of radius ``thickness / 2``
  (exactly what a pymunk segment shape with that radius is);
* ``box``      — an oriented rectangle (``center``, ``size``, ``yaw_deg``);
* ``cylinder`` — a disc (``center``, ``radius``).

The scenario ``bounds`` rectangle is a fence of zero thickness around everything.

For ray casting the solids are split into boundary primitives that are *exact*: a capsule's
boundary is covered by its two offset side segments and its two end discs, a box's by its four
edges, a disc's by itself.  The first hit of a ray on the union of these primitives is the first
hit on the solid, so ranges agree with the analytic geometry to floating-point precision.

All lengths are metres; arrays are float64.  The kernels are numba-compiled and loop over
robots x rays x primitives in machine code (never a Python loop per ray).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

__all__ = ["ObstacleSet", "cast_rays", "wrap_angle", "rotate"]


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi), rad: a float for a float, an array for an array."""
    a = a if isinstance(a, float) else np.asarray(a)
    return (a + np.pi) % (2 * np.pi) - np.pi


def rotate(points: np.ndarray, angle: float) -> np.ndarray:
    """Points ``(..., 2)`` rotated by ``angle`` (rad) counter-clockwise about the origin."""
    c, s = np.cos(angle), np.sin(angle)
    p = np.asarray(points, float)
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1)


@dataclass(frozen=True)
class ObstacleSet:
    """The static world in array form.

    Attributes:
        capsules: ``(C, 5)`` rows ``[ax, ay, bx, by, r]`` — walls and (with ``a == b``) cylinders.
        boxes: ``(B, 6)`` rows ``[cx, cy, half_x, half_y, cos_yaw, sin_yaw]``.
        bounds: ``(2, 2)`` ``[[xmin, ymin], [xmax, ymax]]``.
        segments: ``(S, 4)`` zero-thickness boundary segments ``[x0, y0, x1, y1]`` for ray casts
            (capsule sides, box edges, the bounds fence).
        discs: ``(D, 3)`` boundary discs ``[cx, cy, r]`` for ray casts (cylinders, capsule caps).
    """

    capsules: np.ndarray
    boxes: np.ndarray
    bounds: np.ndarray
    segments: np.ndarray
    discs: np.ndarray

    @staticmethod
    def from_obstacles(obstacles: list, bounds: np.ndarray) -> ObstacleSet:
        """Build from scenario obstacles (objects with ``kind`` and the kind's fields)."""
        caps, boxes, segs, discs = [], [], [], []
        for ob in obstacles:
            if ob.kind == "wall":
                a, b, r = np.asarray(ob.a, float), np.asarray(ob.b, float), 0.5 * ob.thickness
                caps.append([a[0], a[1], b[0], b[1], r])
                d = b - a
                n = np.array([-d[1], d[0]]) / max(np.hypot(*d), 1e-12)
                for s in (1.0, -1.0):
                    p0, p1 = a + s * r * n, b + s * r * n
                    segs.append([p0[0], p0[1], p1[0], p1[1]])
                discs.append([a[0], a[1], r])
                discs.append([b[0], b[1], r])
            elif ob.kind == "cylinder":
                c = np.asarray(ob.center, float)
                caps.append([c[0], c[1], c[0], c[1], ob.radius])
                discs.append([c[0], c[1], ob.radius])
            elif ob.kind == "box":
                c = np.asarray(ob.center, float)
                hx, hy = 0.5 * ob.size[0], 0.5 * ob.size[1]
                cy, sy = np.cos(np.radians(ob.yaw_deg)), np.sin(np.radians(ob.yaw_deg))
                boxes.append([c[0], c[1], hx, hy, cy, sy])
                corners = box_corners(c, (hx, hy), np.radians(ob.yaw_deg))
                for k in range(4):
                    p0, p1 = corners[k], corners[(k + 1) % 4]
                    segs.append([p0[0], p0[1], p1[0], p1[1]])
            else:  # pragma: no cover - the scenario loader rejects unknown kinds first
                raise ValueError(f"unknown obstacle kind {ob.kind!r}")
        bnd = np.asarray(bounds, float).reshape(2, 2)
        (x0, y0), (x1, y1) = bnd
        fence = [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
        segs.extend(fence)
        return ObstacleSet(
            capsules=np.asarray(caps, float).reshape(-1, 5),
            boxes=np.asarray(boxes, float).reshape(-1, 6),
            bounds=bnd,
            segments=np.asarray(segs, float).reshape(-1, 4),
            discs=np.asarray(discs, float).reshape(-1, 3),
        )

    def signed_distance(self, points: np.ndarray, include_bounds: bool = True) -> np.ndarray:
        """Signed distance (m) from each point to the nearest obstacle solid.

        Args:
            points: ``(P, 2)`` positions.
            include_bounds: also count the bounds fence (distance to the nearest side).

        Returns:
            ``(P,)`` distances, negative inside an obstacle.
        """
        pts = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 2))
        d = _signed_distance(pts, self.capsules, self.boxes)
        if include_bounds:
            (x0, y0), (x1, y1) = self.bounds
            fence = np.minimum.reduce(
                [pts[:, 0] - x0, x1 - pts[:, 0], pts[:, 1] - y0, y1 - pts[:, 1]]
            )
            d = np.minimum(d, fence)
        return d

    def clearances(self, positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Gaps (m) of discs of ``radius`` at ``positions (N, 2)``: to the nearest obstacle or the
        bounds, and to the nearest other disc; negative when overlapping."""
        p = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 2)
        return _clearances(p, self.capsules, self.boxes, self.bounds, float(radius))


@nb.njit(cache=True)
def _clearances(p, caps, boxes, bounds, radius):  # pragma: no cover - compiled
    n = p.shape[0]
    d, rr = np.empty(n), np.empty(n)
    _clearances_into(p, caps, boxes, bounds, radius, d, rr, np.empty(n))
    return d, rr


@nb.njit(cache=True, _nrt=False)
def _clearances_into(p, caps, boxes, bounds, radius, d, rr, near):  # pragma: no cover - compiled
    """:func:`_clearances` into ``d`` and ``rr`` ``(N,)``; ``near``: an ``(N,)`` work array."""
    _signed_distance_into(p, caps, boxes, d)
    n = p.shape[0]
    # each robot's least gap to a teammate, sqrt(d2) - 2 r minimised over them: both steps are
    # monotone in floating point, so it is the gap of the least squared distance, bit for bit;
    # and a pair's squared distance is the same from either end, so each pair is computed once
    near[:] = np.inf
    for i in range(n):
        fence = min(p[i, 0] - bounds[0, 0], bounds[1, 0] - p[i, 0], p[i, 1] - bounds[0, 1], bounds[1, 1] - p[i, 1])
        d[i] = min(d[i], fence) - radius
        for j in range(i + 1, n):
            d2 = (p[i, 0] - p[j, 0]) ** 2 + (p[i, 1] - p[j, 1]) ** 2
            if d2 < near[i]:
                near[i] = d2
            if d2 < near[j]:
                near[j] = d2
    for i in range(n):
        rr[i] = np.sqrt(near[i]) - 2 * radius


def box_corners(center: np.ndarray, half: tuple[float, float], yaw: float) -> np.ndarray:
    """Corners ``(4, 2)`` of an oriented rectangle, counter-clockwise."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[-half[0], -half[1]], [half[0], -half[1]], [half[0], half[1]], [-half[0], half[1]]])
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(center, float) + local @ rot.T


@nb.njit(cache=True)
def _signed_distance(pts, caps, boxes):  # pragma: no cover - compiled
    out = np.empty(pts.shape[0])
    _signed_distance_into(pts, caps, boxes, out)
    return out


@nb.njit(cache=True, _nrt=False)
def _signed_distance_into(pts, caps, boxes, out):  # pragma: no cover - compiled
    for p in range(pts.shape[0]):
        px, py = pts[p, 0], pts[p, 1]
        best = np.inf
        for k in range(caps.shape[0]):
            ax, ay, bx, by, r = caps[k, 0], caps[k, 1], caps[k, 2], caps[k, 3], caps[k, 4]
            ex, ey = bx - ax, by - ay
            ll = ex * ex + ey * ey
            t = 0.0
            if ll > 0.0:
                t = ((px - ax) * ex + (py - ay) * ey) / ll
                t = min(1.0, max(0.0, t))
            dx, dy = px - (ax + t * ex), py - (ay + t * ey)
            d = np.sqrt(dx * dx + dy * dy) - r
            if d < best:
                best = d
        for k in range(boxes.shape[0]):
            cx, cy, hx, hy, c, s = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3], boxes[k, 4], boxes[k, 5]
            lx = c * (px - cx) + s * (py - cy)
            ly = -s * (px - cx) + c * (py - cy)
            qx, qy = abs(lx) - hx, abs(ly) - hy
            ox, oy = max(qx, 0.0), max(qy, 0.0)
            d = np.sqrt(ox * ox + oy * oy) + min(max(qx, qy), 0.0)
            if d < best:
                best = d
        out[p] = best


_BINS = 64  # bins of a robot's rays by direction (a power of two), for the cull in :func:`_cast`
_PER_RAD = _BINS / (2.0 * np.pi)
_ANG_MARGIN = 1e-6  # rad: a primitive's interval of directions is widened by this (rounding)
#: atan(t) ~ t * P(t^2) on [0, 1], a least-squares fit (weighted towards its largest errors)
_ATAN_C = (0.9999994323970148, -0.3333009661715834, 0.19948430832095942, -0.13915510859871602,
           0.09655669616316288, -0.056056628505830236, 0.0219427982046336, -0.0040724049332795526)
_ATAN_ERR = 1e-6  # rad: a bound of :func:`_atan2_approx`'s error (measured: 4.1e-8), added to the margins


@nb.njit(cache=True, inline="always")
def _atan2_approx(y, x):  # pragma: no cover
    """``arctan2(y, x)`` within ``_ATAN_ERR`` (rad), for the cull only (tests/test_sensors.py
    checks the bound); 7-15 times faster than ``np.arctan2`` in a compiled loop of 2 million
    (a microbenchmark, no committed rows)."""
    ax, ay = abs(x), abs(y)
    mx, mn = max(ax, ay), min(ax, ay)
    if mx == 0.0:
        return 0.0
    t = mn / mx
    t2 = t * t
    c = _ATAN_C
    a = t * (c[0] + t2 * (c[1] + t2 * (c[2] + t2 * (c[3] + t2 * (c[4] + t2 * (c[5] + t2 * (c[6] + t2 * c[7])))))))
    if ay > ax:
        a = 0.5 * np.pi - a
    if x < 0.0:
        a = np.pi - a
    if y < 0.0:
        a = -a
    return a


@nb.njit(cache=True, inline="always")
def _bins_of(lo, hi):  # pragma: no cover
    """``(b_lo, b_hi)``: the bins of the directions ``[lo, hi]`` (rad) to visit, each taken
    modulo ``_BINS`` (every bin once at most)."""
    b_lo = int(np.floor(lo * _PER_RAD))
    b_hi = int(np.floor(hi * _PER_RAD))
    if b_hi - b_lo >= _BINS - 1:
        b_lo, b_hi = 0, _BINS - 1
    return b_lo, b_hi


@nb.njit(cache=True)
def _cast(origins, angles, segs, discs, robots, self_index, max_range):  # pragma: no cover
    """Nearest hit of every ray on the static primitives and on the teammates' discs
    (:func:`_cast_shared` without a shared order: each robot's rays sorted on their own)."""
    none = np.empty(0)
    return _cast_shared(origins, angles, segs, discs, robots, self_index, max_range, none, none, np.empty((0, 2)))


#: |heading| (rad) up to which a robot's rays are binned in its own frame (see :func:`_cast_shared`)
_SHARED_FRAME_MAX = 1e3


@nb.njit(cache=True, _nrt=False)
def _sort_rays(angles, ray_bin, count, fill, order):  # pragma: no cover
    """Counting sort of the rays ``angles (K,)`` (rad) into ``_BINS`` bins by direction: bin b's
    rays are ``order[count[b]:count[b + 1]]`` (the bin of angle a is ``floor(a / width)`` modulo
    ``_BINS``, so a and a + 2 pi share it)."""
    count[:] = 0
    for j in range(angles.shape[0]):
        b = int(np.floor(angles[j] * _PER_RAD)) & (_BINS - 1)
        ray_bin[j] = b
        count[b + 1] += 1
    for b in range(_BINS):
        count[b + 1] += count[b]
        fill[b] = count[b]
    for j in range(angles.shape[0]):
        order[fill[ray_bin[j]]] = j
        fill[ray_bin[j]] += 1


@nb.njit(cache=True)
def cast_work(n_r, n_k, n_s, n_d):  # pragma: no cover - compiled
    """The work arrays of :func:`_cast_shared_into` for up to ``n_r`` robots of ``n_k`` rays,
    ``n_s`` segments and ``n_d`` discs (teammates included): ``(obst (n_r, n_k), mate (n_r,
    n_k), floats, ints, flags)``.  The last int says how the rays are sorted now (-1: not yet),
    so a set reused for the same offsets (the worlds of a batch) sorts them by their offsets
    once."""
    ib = np.empty(_BINS + 1 + _BINS + 2 * n_k + 2 * n_s + 2 * n_d + 1, np.int64)
    ib[ib.shape[0] - 1] = -1
    return np.empty((n_r, n_k)), np.empty((n_r, n_k)), np.empty(2 * n_k + 4 * n_s + 2 * n_d), ib, np.empty(n_k, np.bool_)


@nb.njit(cache=True)
def _cast_shared(origins, angles, segs, discs, robots, self_index, max_range, headings, offsets, rot):  # pragma: no cover
    """:func:`_cast_shared_into` in work arrays of its own: returns ``(obst, mate)``."""
    obst, mate, fb, ib, have = cast_work(angles.shape[0], angles.shape[1], segs.shape[0], discs.shape[0] + robots.shape[0])
    _cast_shared_into(origins, angles, segs, discs, robots, self_index, max_range, headings, offsets, rot, obst, mate, fb, ib, have)
    return obst, mate


@nb.njit(cache=True, _nrt=False)
def _cast_shared_into(origins, angles, segs, discs, robots, self_index, max_range, headings, offsets, rot, obst, mate, fb, ib, have):  # pragma: no cover
    """Nearest hit of every ray on the static primitives and on the teammates' discs.

    ``headings (R,)`` and ``offsets (K,)`` (rad) may say that robot i's rays are
    ``angles[i, j] = headings[i] + offsets[j]``; the rays are then sorted once, by their
    offsets, and each robot's primitives are binned in its own frame (their directions less
    its heading).  A ray's direction in that frame differs from its offset by rounding only,
    about ``|heading| * 1e-16`` rad, far inside the ``_ANG_MARGIN`` the intervals are widened by;
    a robot whose heading exceeds ``_SHARED_FRAME_MAX`` sorts its own rays.  Empty ``offsets``:
    every robot sorts its own.  Either way the same rays are tested, so the distances are the
    same bit for bit.

    ``rot`` ``(K, 2)``, the cosine and sine of each offset, asks for *rotated* directions: ray
    j of robot i then points along ``(cos h_i, sin h_i)`` turned by ``rot[j]`` (four products)
    instead of the ``cos`` and ``sin`` of the rounded sum ``h_i + offsets[j]``, 2 x K C-library
    calls per robot; the two differ by rounding only (see
    :data:`deform_env.sensors.RAY_DIRECTIONS`).  A robot whose heading exceeds
    ``_SHARED_FRAME_MAX`` keeps the exact directions.  ``rot`` of no rows (or no shared
    offsets): the exact directions.

    A robot's rays are first sorted into ``_BINS`` bins by direction.  Every primitive within
    the range is given its interval of directions as seen from the ray origin, widened by
    ``_ANG_MARGIN`` (every direction when the origin lies inside a disc, or on or next to a
    segment): for a disc an upper bound of its angular radius about its centre's direction,
    for a segment the angle it subtends from its first end (anticlockwise).  Each primitive is
    tested against the rays of the bins its interval touches only (a disc, against those of
    them within its interval), so a ray in a bin that no primitive touches hits nothing, and
    its direction is not even computed.  A ray left out misses, so each distance is the
    minimum over the same hits as testing every primitive against every ray, bit for bit.
    """
    n_r, n_k = angles.shape
    n_s, n_d = segs.shape[0], discs.shape[0] + robots.shape[0]
    # the hits into ``obst`` and ``mate`` ``(R, K)``; the work arrays as views of the buffers of
    # :func:`cast_work` (``fb``, ``ib``, ``have``)
    obst[:] = np.inf
    mate[:] = np.inf
    o = 0
    dxs, dys = fb[o : o + n_k], fb[o + n_k : o + 2 * n_k]
    o += 2 * n_k
    rel = fb[o : o + 4 * n_s].reshape(n_s, 4)  # kept segments: start relative to the origin, direction
    o += 4 * n_s
    disc_ac, disc_half = fb[o : o + n_d], fb[o + n_d : o + 2 * n_d]  # per disc its interval: centre direction and half-width, rad (inf: every ray)
    count = ib[: _BINS + 1]  # (zeroed by the sort)
    o = _BINS + 1
    fill = ib[o : o + _BINS]
    o += _BINS
    order, ray_bin = ib[o : o + n_k], ib[o + n_k : o + 2 * n_k]
    o += 2 * n_k
    seg_lo, seg_hi = ib[o : o + n_s], ib[o + n_s : o + 2 * n_s]  # the kept segments' bins
    o += 2 * n_s
    disc_lo, disc_hi = ib[o : o + n_d], ib[o + n_d : o + 2 * n_d]  # per disc its bins (b_lo > b_hi: out of range)
    have = have[:n_k]  # the ray's direction is computed
    shared = offsets.shape[0] == n_k and n_k > 0
    rotate = shared and rot.shape[0] == n_k
    last = ib.shape[0] - 1
    sorted_as = ib[last]  # how the rays are sorted now: 0 by offset, 1 by the last robot's own angles, -1 not yet
    if shared and sorted_as != 0:  # the rays by their offsets, once for every robot
        _sort_rays(offsets, ray_bin, count, fill, order)
        sorted_as = 0
    for i in range(n_r):
        ox, oy = origins[i, 0], origins[i, 1]
        # the rays, bucketed by direction: in the robot's frame (less its heading) when shared
        frame = 0.0
        if shared and abs(headings[i]) <= _SHARED_FRAME_MAX:
            frame = headings[i]
            if sorted_as != 0:
                _sort_rays(offsets, ray_bin, count, fill, order)
                sorted_as = 0
        else:
            _sort_rays(angles[i], ray_bin, count, fill, order)
            sorted_as = 1
        # segments: cull those whose bounding box lies beyond the range; the others' directions
        ns = 0
        for k in range(segs.shape[0]):
            x0, y0, x1, y1 = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
            dx = max(min(x0, x1) - ox, 0.0, ox - max(x0, x1))
            dy = max(min(y0, y1) - oy, 0.0, oy - max(y0, y1))
            if dx * dx + dy * dy <= max_range * max_range:
                px, py, ex, ey = x0 - ox, y0 - oy, x1 - x0, y1 - y0
                rel[ns, 0], rel[ns, 1] = px, py
                rel[ns, 2], rel[ns, 3] = ex, ey
                ns += 1
                qx, qy = px + ex, py + ey  # the far end, from the origin
                cr = px * qy - py * qx
                dot = px * qx + py * qy
                sub = _atan2_approx(abs(cr), dot)  # the angle the segment subtends, [0, pi], within _ATAN_ERR
                lp2, lq2 = px * px + py * py, qx * qx + qy * qy
                if min(lp2, lq2) < 1e-12 or sub > np.pi - 0.05 or abs(cr) <= 1e-9 * np.sqrt(lp2 * lq2):
                    # the origin on the segment, next to it, or on (or next to) its line, where the
                    # hit test's terms can be rounding alone: every direction, as the plain test
                    seg_lo[ns - 1], seg_hi[ns - 1] = 0, _BINS - 1
                else:
                    # its first end's direction (anticlockwise), within _ATAN_ERR, and the interval
                    # widened by both approximations' errors
                    a0 = _atan2_approx(py, px) if cr >= 0.0 else _atan2_approx(qy, qx)
                    seg_lo[ns - 1], seg_hi[ns - 1] = _bins_of(a0 - frame - _ANG_MARGIN - _ATAN_ERR, a0 - frame + sub + _ANG_MARGIN + 2.0 * _ATAN_ERR)
        # discs (obstacles, then teammates): those within the range, and their directions
        for k in range(n_d):
            disc_lo[k], disc_hi[k] = 1, 0
            mine = k >= discs.shape[0]
            if mine:
                m = k - discs.shape[0]
                if m == self_index[i]:
                    continue
                cx, cy, r = robots[m, 0], robots[m, 1], robots[m, 2]
                rr = max_range + r + 1e-6  # teammates within the range (1 um of margin for rounding)
            else:
                cx, cy, r = discs[k, 0], discs[k, 1], discs[k, 2]
                rr = max_range + r
            fx, fy = cx - ox, cy - oy
            d2 = fx * fx + fy * fy
            if d2 > rr * rr:
                continue
            rw = r + 1e-6
            if d2 <= 2.0 * rw * rw:  # the origin inside the disc, or near it: every ray
                disc_lo[k], disc_hi[k] = 0, _BINS - 1
                disc_ac[k], disc_half[k] = 0.0, np.inf
            else:
                # asin(x) <= x / sqrt(1 - x^2): rw / sqrt(d2 - rw^2) bounds the angular radius
                ac = _atan2_approx(fy, fx)
                half = rw / np.sqrt(d2 - rw * rw) + _ANG_MARGIN + _ATAN_ERR
                disc_lo[k], disc_hi[k] = _bins_of(ac - frame - half, ac - frame + half)
                disc_ac[k], disc_half[k] = ac, half + _ANG_MARGIN
        if rotate and abs(headings[i]) <= _SHARED_FRAME_MAX:  # every ray's direction: the heading's turned by its offset
            ch, sh = np.cos(headings[i]), np.sin(headings[i])
            for j in range(n_k):
                dxs[j] = ch * rot[j, 0] - sh * rot[j, 1]
                dys[j] = sh * rot[j, 0] + ch * rot[j, 1]
            have[:] = True
        else:
            have[:] = False
        # every segment against the rays of the bins its interval touches (its hits, as the
        # plain test of every ray finds them; the least over them is the same in any order)
        for q in range(ns):
            px, py, ex, ey = rel[q, 0], rel[q, 1], rel[q, 2], rel[q, 3]
            nt = px * ey - py * ex
            for bu in range(seg_lo[q], seg_hi[q] + 1):
                b = bu & (_BINS - 1)
                for r_ in range(count[b], count[b + 1]):
                    j = order[r_]
                    if not have[j]:
                        dxs[j], dys[j] = np.cos(angles[i, j]), np.sin(angles[i, j])
                        have[j] = True
                    dxr, dyr = dxs[j], dys[j]
                    den = dxr * ey - dyr * ex
                    nu = px * dyr - py * dxr
                    # the hit test t = nt / den >= 0, 0 <= s = nu / den <= 1 (den != 0) without
                    # branches: a quotient has the sign of its numerator times the denominator's,
                    # and for |nu| > |den| the rounded s exceeds 1 (the least such quotient,
                    # 1 + ulp(den) / |den|, lies above the midpoint 1 + 2^-53), so s <= 1 is
                    # |nu| <= |den|; t itself is the one division, as before
                    ok = ((den > 0.0) & (nt >= 0.0) & (nu >= 0.0) & (nu <= den)) | ((den < 0.0) & (nt <= 0.0) & (nu <= 0.0) & (nu >= den))
                    t = nt / (den if ok else 1.0)
                    cur = obst[i, j]
                    obst[i, j] = t if ok & (t < cur) else cur
        for k in range(n_d):
            if disc_lo[k] > disc_hi[k]:
                continue
            mine = k >= discs.shape[0]
            if mine:
                m = k - discs.shape[0]
                cx, cy, r = robots[m, 0], robots[m, 1], robots[m, 2]
            else:
                cx, cy, r = discs[k, 0], discs[k, 1], discs[k, 2]
            out = mate if mine else obst
            for bu in range(disc_lo[k], disc_hi[k] + 1):
                b = bu & (_BINS - 1)
                for q in range(count[b], count[b + 1]):
                    j = order[q]
                    # a ray outside the interval misses; its direction is computed on first need
                    d = angles[i, j] - disc_ac[k]
                    d -= 2.0 * np.pi * np.floor((d + np.pi) / (2.0 * np.pi))  # to [-pi, pi), about
                    if abs(d) > disc_half[k]:
                        continue
                    if not have[j]:
                        dxs[j], dys[j] = np.cos(angles[i, j]), np.sin(angles[i, j])
                        have[j] = True
                    t = _ray_disc(ox, oy, dxs[j], dys[j], cx, cy, r)
                    if t < out[i, j]:
                        out[i, j] = t
    ib[last] = sorted_as


@nb.njit(cache=True, inline="always")
def _ray_disc(ox, oy, dx, dy, cx, cy, r):  # pragma: no cover
    fx, fy = ox - cx, oy - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    sq = np.sqrt(disc)
    t_far = -b + sq
    if t_far < 0.0:
        return np.inf
    return max(-b - sq, 0.0)


def cast_rays(
    obstacles: ObstacleSet,
    origins: np.ndarray,
    angles: np.ndarray,
    max_range: float,
    robots: np.ndarray | None = None,
    self_index: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Cast rays from several robots at once.

    Args:
        obstacles: the static world.
        origins: ``(R, 2)`` ray origins (robot centres), metres.
        angles: ``(R, K)`` world-frame ray angles, radians.
        max_range: primitives (teammate discs too) farther than this are culled (hits beyond it
            may still be reported, or not).
        robots: ``(M, 3)`` teammate discs ``[x, y, radius]`` (optional).
        self_index: ``(R,)`` index into ``robots`` of the casting robot itself (skipped), or -1.

    Returns:
        ``(obstacle_hits, teammate_hits)``, each ``(R, K)`` distances along the ray, ``inf`` for
        no hit.
    """
    origins = np.ascontiguousarray(origins, dtype=np.float64).reshape(-1, 2)
    angles = np.ascontiguousarray(angles, dtype=np.float64).reshape(origins.shape[0], -1)
    if robots is None:
        robots = np.zeros((0, 3))
    if self_index is None:
        self_index = np.full(origins.shape[0], -1, np.int64)
    return _cast(
        origins,
        angles,
        obstacles.segments,
        obstacles.discs,
        np.ascontiguousarray(robots, dtype=np.float64).reshape(-1, 3),
        np.ascontiguousarray(self_index, dtype=np.int64),
        float(max_range),
    )
